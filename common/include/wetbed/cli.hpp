#pragma once
// The command lines of wetbed's binaries, parsed by CLI11 (cli.cpp), with the
// rules all of them keep:
//   - an option's value follows it (--out FILE) or its '=' (--out=FILE); it
//     is not empty, and not another option of the same command (-o
//     --overwrite lacks the folder: "-o needs a value");
//   - a flag takes no value ("--quiet takes no value ('--quiet=no')");
//   - an option given twice keeps its last value;
//   - a word that no option or positional takes is refused by name
//     ("unknown option '--nodes'", "unexpected argument 'x'"); words after
//     "--" are positionals.
// Every refusal is a UsageError, which each binary reports with its usage
// text and exit code 2. --help / -h is CLI::CallForHelp: each binary prints
// its own help text for it.
#include <CLI/CLI.hpp>

#include <stdexcept>
#include <string>
#include <vector>

namespace wetbed::cli {

class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Sets the rules above on an App (call before adding options and
// subcommands, which inherit them). Flags are added without a variable
// (app.add_flag("--quiet")) and read with given(): a bool variable would
// make CLI11 convert "--quiet=no" before the rule above can refuse it.
void setup(CLI::App& app);

// Parses `words` (the program's arguments without its name) into `app`.
// Throws UsageError, or CLI::CallForHelp for --help / -h.
void parse(CLI::App& app, const std::vector<std::string>& words);
void parse(CLI::App& app, int argc, const char* const* argv);

// For a program whose options come before a command word: parses the options
// up to the first positional and returns it with every word after it (the
// command and its own words, unparsed); {} when there is none.
std::vector<std::string> parse_before_command(CLI::App& app, const std::vector<std::string>& words);

// A flag given on the command line (count > 0).
inline bool given(const CLI::App& app, const std::string& name) { return app.count(name) > 0; }

}  // namespace wetbed::cli
