#include "wetbed/cli.hpp"

#include <algorithm>
#include <set>

namespace wetbed::cli {

namespace {

// The values and flags of one App, by the rules in cli.hpp.
void check_options(const CLI::App& app) {
  for (const CLI::Option* o : app.get_options()) {
    if (o == app.get_help_ptr() || o == app.get_help_all_ptr() || !o->nonpositional()) continue;
    const std::string name = o->get_name();
    const bool flag = o->get_expected_min() == 0;
    for (const std::string& r : o->results()) {
      if (flag) {
        // A plain flag's result is "true"; --flag=VALUE gives VALUE.
        if (r != "true") throw UsageError(name + " takes no value ('" + name + "=" + r + "')");
        continue;
      }
      if (r.empty()) throw UsageError(name + " needs a value (got an empty one)");
      if (r.size() > 1 && r[0] == '-' && app.get_option_no_throw(r) != nullptr) throw UsageError(name + " needs a value");
    }
  }
}

// After CLI11's parse: values, flags and leftover words, by the rules in cli.hpp.
void check(const CLI::App& app, const std::set<std::string>& after_dashes) {
  check_options(app);
  for (const std::string& r : app.remaining(false)) {
    if (r == "--") continue;
    if (r.size() > 1 && r[0] == '-' && !after_dashes.count(r)) throw UsageError("unknown option '" + r + "'");
    throw UsageError("unexpected argument '" + r + "'");
  }
  for (const CLI::App* sub : app.get_subcommands()) check(*sub, after_dashes);
}

// CLI11's parse, its errors as UsageError (help passes through).
void run_parse(CLI::App& app, const std::vector<std::string>& words) {
  std::vector<std::string> reversed(words.rbegin(), words.rend());  // CLI11 takes them last first
  try {
    app.parse(reversed);
  } catch (const CLI::CallForHelp&) {
    throw;
  } catch (const CLI::CallForAllHelp&) {
    throw;
  } catch (const CLI::CallForVersion&) {
    throw;
  } catch (const CLI::ArgumentMismatch& e) {
    // "--count: 1 required TEXT missing": the option ended the words.
    const std::string m = e.what();
    const size_t colon = m.find(':');
    if (colon != std::string::npos && m.find("missing", colon) != std::string::npos)
      throw UsageError(m.substr(0, colon) + " needs a value");
    throw UsageError(m);
  } catch (const CLI::ParseError& e) {
    throw UsageError(e.what());
  }
}

}  // namespace

void setup(CLI::App& app) {
  app.allow_extras();
  app.option_defaults()->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);
}

void parse(CLI::App& app, const std::vector<std::string>& words) {
  std::set<std::string> after_dashes;
  const auto dashes = std::find(words.begin(), words.end(), "--");
  if (dashes != words.end()) after_dashes.insert(dashes + 1, words.end());
  run_parse(app, words);
  check(app, after_dashes);
}

std::vector<std::string> parse_before_command(CLI::App& app, const std::vector<std::string>& words) {
  app.prefix_command();
  run_parse(app, words);
  check_options(app);
  std::vector<std::string> rest = app.remaining(false);
  if (!rest.empty() && rest[0].size() > 1 && rest[0][0] == '-') throw UsageError("unknown option '" + rest[0] + "'");
  return rest;
}

void parse(CLI::App& app, int argc, const char* const* argv) {
  parse(app, std::vector<std::string>(argv + (argc > 0 ? 1 : 0), argv + argc));
}

}  // namespace wetbed::cli
