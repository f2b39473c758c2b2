#pragma once
// The client's JSON output (--json): JSON text and the JSON forms of the
// API's resources. Objects are on one line, keys in the order they are added;
// NaN and infinity are null.
#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include "wetbed/v1/wetbed.pb.h"

namespace wetbed::client {

namespace pb = ::wetbed::v1;

std::string json_number(double x);
// A JSON string; bytes that start no valid UTF-8 sequence become U+FFFD.
std::string json_string(const std::string& s);
std::string json_value(const pb::SweepValue& v);

// A JSON object built key by key, on one line; values are JSON text. Keys
// keep the order they were added in.
class JsonObject {
 public:
  JsonObject& raw(const std::string& key, const std::string& json) {
    body_ += (body_.empty() ? "" : ", ") + json_string(key) + ": " + json;
    return *this;
  }
  JsonObject& str(const std::string& key, const std::string& s) { return raw(key, json_string(s)); }
  JsonObject& num(const std::string& key, double x) { return raw(key, json_number(x)); }
  JsonObject& integer(const std::string& key, int64_t n) { return raw(key, std::to_string(n)); }
  JsonObject& boolean(const std::string& key, bool b) { return raw(key, b ? "true" : "false"); }
  std::string text() const { return "{" + body_ + "}"; }

 private:
  std::string body_;
};

std::string json_array(const std::vector<std::string>& items);

// A protobuf map as a JSON object with its keys sorted (a protobuf map's
// own order is unspecified).
template <class Map, class Value>
std::string json_map(const Map& m, Value value) {
  std::vector<std::string> keys;
  for (const auto& kv : m) keys.push_back(kv.first);
  std::sort(keys.begin(), keys.end());
  JsonObject o;
  for (const auto& k : keys) o.raw(k, value(m.at(k)));
  return o.text();
}

// RFC 3339 in UTC ("2024-05-01T12:00:00.250Z"); null when not set.
std::string json_time(bool has, const google::protobuf::Timestamp& t);
// x, or null when `has` is false.
std::string optional_json(bool has, double x);

std::string counts_json(const pb::JobCounts& n);
JsonObject sweep_json(const pb::Sweep& s);
std::string progress_json(const pb::Job& j);
// The result's numbers, units, file size and checksum; null without a result.
std::string result_json(const pb::Job& j);
std::string attempt_json(const pb::Attempt& at);
// One job; with `full`, also its scene and attempts (JOB_VIEW_FULL).
std::string job_json(const pb::Job& j, bool full);

}  // namespace wetbed::client
