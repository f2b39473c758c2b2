#pragma once
// The commands of `wetbed`, one file per family in client/commands/. Each
// takes the connection and its own words (after the command's name) and
// returns the exit code (README.md "Exit codes").
#include <string>
#include <vector>

#include "client.hpp"

namespace wetbed::client {

int cmd_submit(const Cli& c, const std::vector<std::string>& words);    // submit.cpp
int cmd_status(const Cli& c, const std::vector<std::string>& words);    // status_watch.cpp
int cmd_watch(const Cli& c, const std::vector<std::string>& words);     // status_watch.cpp
int cmd_results(const Cli& c, const std::vector<std::string>& words);   // results.cpp
int cmd_download(const Cli& c, const std::vector<std::string>& words);  // download.cpp
int cmd_cancel(const Cli& c, const std::vector<std::string>& words);    // cancel_retry.cpp
int cmd_retry(const Cli& c, const std::vector<std::string>& words);     // cancel_retry.cpp
int cmd_bundle(const Cli& c, const std::vector<std::string>& words);    // bundle.cpp
int cmd_plot(const Cli& c, const std::vector<std::string>& words);      // plot.cpp

}  // namespace wetbed::client
