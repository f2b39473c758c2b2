#pragma once
// The client's JSON output (--json): the JSON forms of the API's resources,
// written by nlohmann-json. Objects are on one line, keys in the order they
// are added; NaN and infinity are null.
#include <algorithm>
#include <cstdint>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "wetbed/v1/wetbed.pb.h"

namespace wetbed::client {

namespace pb = ::wetbed::v1;

// JSON values are nlohmann::json's, keys in insertion order.
using Json = nlohmann::ordered_json;

// The text of a value on one line (nlohmann's dump, numbers in shortest
// round-trip form); bytes that start no valid UTF-8 sequence (a local file
// name in another encoding) become U+FFFD.
std::string json_text(const Json& j);

// x; null for NaN and infinity (JSON has neither).
Json json_number(double x);
Json json_value(const pb::SweepValue& v);

// A JSON object built key by key, in the order the keys are added.
class JsonObject {
 public:
  JsonObject& raw(const std::string& key, Json value) {
    o_[key] = std::move(value);
    return *this;
  }
  JsonObject& str(const std::string& key, const std::string& s) { return raw(key, s); }
  JsonObject& num(const std::string& key, double x) { return raw(key, json_number(x)); }
  JsonObject& integer(const std::string& key, int64_t n) { return raw(key, n); }
  JsonObject& boolean(const std::string& key, bool b) { return raw(key, b); }
  const Json& json() const { return o_; }
  std::string text() const { return json_text(o_); }

 private:
  Json o_ = Json::object();
};

// A protobuf map as a JSON object with its keys sorted (a protobuf map's
// own order is unspecified).
template <class Map, class Value>
Json json_map(const Map& m, Value value) {
  std::vector<std::string> keys;
  for (const auto& kv : m) keys.push_back(kv.first);
  std::sort(keys.begin(), keys.end());
  Json o = Json::object();
  for (const auto& k : keys) o[k] = value(m.at(k));
  return o;
}

// RFC 3339 in UTC ("2024-05-01T12:00:00.250Z"); null when not set.
Json json_time(bool has, const google::protobuf::Timestamp& t);
// x, or null when `has` is false.
Json optional_json(bool has, double x);

Json counts_json(const pb::JobCounts& n);
JsonObject sweep_json(const pb::Sweep& s);
Json progress_json(const pb::Job& j);
// The result's numbers, units, file size and checksum; null without a result.
Json result_json(const pb::Job& j);
Json attempt_json(const pb::Attempt& at);
// One job; with `full`, also its scene and attempts (JOB_VIEW_FULL).
Json job_json(const pb::Job& j, bool full);

}  // namespace wetbed::client
