#pragma once
// `wetbed COMMAND --help`: what one command does, its options and exit codes
// (help.cpp). `wetbed --help` is the overview in main.cpp.
#include <string>

namespace wetbed::client {

// The help of one command ("submit", "results", ...); "" for a name that is
// no command (or `workers`, which has its own).
std::string command_help(const std::string& command);

}  // namespace wetbed::client
