#include "sweep.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <optional>
#include <set>
#include <sstream>
#include <tuple>
#include <toml++/toml.h>

#include "wetbed/core/errors.hpp"
#include "wetbed/core/message_text.hpp"
#include "wetbed/run/branch.hpp"
#include "wetbed/scene/scene.hpp"
#include "wetbed/scene/toml_limits.hpp"

namespace wetbed {
namespace {

constexpr int64_t kInt64Max = std::numeric_limits<int64_t>::max();
const char* const kModes[] = {"cartesian", "zip", "list"};

// ---- messages ----------------------------------------------------------

std::string where(const std::string& source, int64_t line) {
  return line > 0 ? source + ":" + std::to_string(line) + ": " : source + ": ";
}

// The location of a dotted key of the spec ("" key: the file itself).
std::string at(const SweepSpec& spec, const std::string& key) {
  const auto it = spec.lines.find(key);
  return where(spec.source, it != spec.lines.end() ? it->second : 0);
}

std::string real_text(double v) {
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.15g", v);
  return buf;
}

// A value as a person would write it in TOML (messages only, so cut to a
// few hundred bytes; the canonical text is Scene::to_toml).
std::string value_text(const SceneValue& v) {
  struct V {
    std::string operator()(bool b) const { return b ? "true" : "false"; }
    std::string operator()(int64_t i) const { return std::to_string(i); }
    std::string operator()(double d) const { return real_text(d); }
    std::string operator()(const std::string& s) const { return "\"" + s + "\""; }
    std::string operator()(const Vec3& a) const {
      return "[" + real_text(a.x) + ", " + real_text(a.y) + ", " + real_text(a.z) + "]";
    }
  };
  return cut_for_message(std::visit(V{}, v));
}

std::string node_text(const toml::node& n) {
  // Strings in double quotes, as the scene parser prints them (toml++ would
  // print a literal string, '3').
  if (auto s = n.value_exact<std::string>()) return cut_for_message("\"" + *s + "\"");
  std::ostringstream o;
  n.visit([&](const auto& x) { o << x; });
  return cut_for_message(o.str());
}

// ---- scene keys --------------------------------------------------------

bool applies(const SceneKeySpec& s, Preset p) {
  return std::find(s.presets.begin(), s.presets.end(), p) != s.presets.end();
}

// Same list (and wording) as the scene parser's messages.
std::string applicable_keys(Preset p) {
  std::string out;
  for (const auto& s : scene_schema())
    if (applies(s, p)) out += (out.empty() ? "" : ", ") + s.name;
  return out;
}

std::string preset_choices() {
  std::string out = "one of";
  for (const auto& c : find_scene_key("preset")->choices) out += " \"" + c + "\"";
  return out;
}

// `where_in` says where the key was given ("in [scene]", "as a sweep axis").
void check_scene_key(const std::string& key, Preset p, const std::string& loc, const std::string& where_in) {
  const SceneKeySpec* spec = find_scene_key(key);
  if (!spec)
    throw SweepError(loc + "unknown scene key '" + key + "' " + where_in + " (preset " + preset_name(p) +
                     " accepts: " + applicable_keys(p) + ")");
  if (!applies(*spec, p))
    throw SweepError(loc + "scene key '" + key + "' " + where_in + " does not apply to preset " + preset_name(p) +
                     " (it accepts: " + applicable_keys(p) + ")");
}

void check_axis_key(const std::string& key, Preset p, const std::string& loc) {
  if (key == "preset")
    throw SweepError(loc + "sweep axis 'preset' is not allowed: a sweep has one preset, set in [scene] "
                           "(submit one sweep per preset)");
  check_scene_key(key, p, loc, "as a sweep axis");
}

// ---- TOML values -------------------------------------------------------

int64_t line_of(const toml::source_region& r) { return static_cast<int64_t>(r.begin.line); }

// Entries of a table in file order (toml++ iterates in key order, but the
// cartesian product nests axes in the order they are written).
std::vector<std::pair<std::string, const toml::node*>> in_file_order(const toml::table& t,
                                                                      std::map<std::string, int64_t>* lines,
                                                                      const std::string& prefix) {
  std::vector<std::tuple<uint32_t, uint32_t, std::string, const toml::node*>> v;
  for (const auto& [k, node] : t) {
    v.emplace_back(k.source().begin.line, k.source().begin.column, std::string(k.str()), &node);
    if (lines) (*lines)[prefix + std::string(k.str())] = k.source().begin.line;
  }
  std::sort(v.begin(), v.end(), [](const auto& a, const auto& b) {
    return std::tie(std::get<0>(a), std::get<1>(a)) < std::tie(std::get<0>(b), std::get<1>(b));
  });
  std::vector<std::pair<std::string, const toml::node*>> out;
  for (const auto& e : v) out.emplace_back(std::get<2>(e), std::get<3>(e));
  return out;
}

std::optional<double> number_of(const toml::node& n) {
  if (auto i = n.value_exact<int64_t>()) return static_cast<double>(*i);
  if (auto d = n.value_exact<double>()) return *d;
  return std::nullopt;
}

// A scene value as the scene parser reads it: a scalar or three numbers.
SceneValue scene_value(const toml::node& n, const std::string& loc, const std::string& what) {
  if (auto b = n.value_exact<bool>()) return *b;
  if (auto i = n.value_exact<int64_t>()) return *i;
  if (auto d = n.value_exact<double>()) return *d;
  if (auto s = n.value_exact<std::string>()) return *s;
  if (const toml::array* a = n.as_array()) {
    Vec3 v;
    if (a->size() != 3) throw SweepError(loc + what + " must be an array of three numbers");
    for (int c = 0; c < 3; ++c) {
      auto x = number_of((*a)[static_cast<size_t>(c)]);
      if (!x) throw SweepError(loc + what + " must be an array of three numbers");
      v[c] = *x;
    }
    return v;
  }
  throw SweepError(loc + what + " = " + node_text(n) +
                   " has an unsupported TOML type: expected a number, string, boolean or array of three numbers");
}

int64_t integer_field(const toml::node& n, const std::string& key, const std::string& loc) {
  if (auto i = n.value_exact<int64_t>()) return *i;
  throw SweepError(loc + "'" + key + "' = " + node_text(n) + " has the wrong type: expected an integer");
}

// ---- linspace / logspace -----------------------------------------------

// 10^e; integer exponents go through strtod so that logspace hits the
// literals 1e-3, 1e-2, ... exactly (pow need not be correctly rounded).
double power_of_ten(double e) {
  if (e == std::round(e) && std::abs(e) < 400) {
    const std::string lit = "1e" + std::to_string(static_cast<int>(e));
    return std::strtod(lit.c_str(), nullptr);
  }
  return std::pow(10.0, e);
}

// a + (b - a) t, or, where b - a overflows (a and b near +-1.8e308 of
// opposite signs), a (1 - t) + b t, which stays finite.
double point_between(double a, double b, double t) {
  const double span = b - a;
  return std::isfinite(span) ? a + span * t : a * (1.0 - t) + b * t;
}

// n points from a to b inclusive; the last is b exactly.
std::vector<double> linspace(double a, double b, int64_t n) {
  std::vector<double> v;
  v.reserve(static_cast<size_t>(n));
  for (int64_t i = 0; i < n; ++i)
    v.push_back(i == n - 1 && n > 1 ? b : n == 1 ? a : point_between(a, b, static_cast<double>(i) / static_cast<double>(n - 1)));
  return v;
}

std::vector<SceneValue> spaced_values(const toml::table& t, const std::string& key, const std::string& loc,
                                      int64_t& spaced_total) {
  const std::string what = "sweep axis '" + key + "'";
  const bool lin = t.contains("linspace");
  if (t.size() != 1 || (!lin && !t.contains("logspace")))
    throw SweepError(loc + what + " must be { linspace = [a, b, n] } or { logspace = [a, b, n] }, got " +
                     node_text(t));
  const char* fn = lin ? "linspace" : "logspace";
  const toml::array* a = t.get(fn)->as_array();
  const std::string form = what + ": " + fn + " = [a, b, n] needs numbers a, b and an integer n";
  if (!a || a->size() != 3) throw SweepError(loc + form + ", got " + node_text(*t.get(fn)));
  const auto lo = number_of((*a)[0]), hi = number_of((*a)[1]);
  const auto n = (*a)[2].value_exact<int64_t>();
  if (!lo || !hi || !n || !std::isfinite(*lo) || !std::isfinite(*hi))
    throw SweepError(loc + form + ", got " + node_text(*a));
  if (*n < 1 || *n > kSpaceCountMax)
    throw SweepError(loc + what + ": " + fn + " n = " + std::to_string(*n) + " is out of range: allowed 1 <= n <= " +
                     std::to_string(kSpaceCountMax));
  if (!lin && (std::abs(*lo) > 300 || std::abs(*hi) > 300))
    throw SweepError(loc + what + ": logspace exponents must be within -300..300 (values 10^a .. 10^b), got " +
                     node_text(*a));
  // The values are made here, before the job count is known: a budget over
  // the whole file keeps a short file with many long axes from taking
  // gigabytes of memory only to be refused as too large.
  spaced_total += *n;
  if (spaced_total > kSpaceCountMax)
    throw SweepError(loc + what + ": " + fn + " n = " + std::to_string(*n) + " brings the sweep's linspace/logspace "
                     "values to " + std::to_string(spaced_total) + "; at most " + std::to_string(kSpaceCountMax) +
                     " are allowed in all");
  std::vector<SceneValue> out;
  for (double x : linspace(*lo, *hi, *n)) out.emplace_back(lin ? x : power_of_ten(x));
  return out;
}

// ---- reading the file ----------------------------------------------------

SweepAxis read_axis(const std::string& key, const toml::node& n, const std::string& loc, int64_t& spaced_total) {
  SweepAxis axis{key, {}};
  if (const toml::table* t = n.as_table()) {
    axis.values = spaced_values(*t, key, loc, spaced_total);
  } else if (const toml::array* a = n.as_array()) {
    for (size_t i = 0; i < a->size(); ++i)
      axis.values.push_back(scene_value((*a)[i], loc, "sweep axis '" + key + "' value " + std::to_string(i)));
  } else {
    throw SweepError(loc + "sweep axis '" + key + "' = " + node_text(n) +
                     " must be an array of values or { linspace = [a, b, n] } or { logspace = [a, b, n] } "
                     "(a single value belongs in [scene])");
  }
  return axis;
}

std::string key_list(const std::vector<std::string>& keys) {
  std::string out;
  for (const auto& k : keys) out += (out.empty() ? "" : ", ") + k;
  return out;
}

// One [[sweep.points]] table: its keys in file order become the axes
// (point 0) or must match them (later points).
void read_point(const toml::table& t, size_t i, SweepSpec& spec) {
  const std::string id = "sweep.points." + std::to_string(i);
  spec.lines[id] = line_of(t.source());
  const std::string loc = at(spec, id);
  const std::string name = "sweep point " + std::to_string(i) + " ([[sweep.points]])";
  if (t.empty()) throw SweepError(loc + name + " is empty: give the point's axis values");
  std::vector<std::string> keys;
  for (const auto& [k, node] : in_file_order(t, nullptr, "")) {
    check_axis_key(k, spec.preset, where(spec.source, line_of(node->source())));
    keys.push_back(k);
  }
  if (i == 0)
    for (const auto& k : keys) spec.axes.push_back({k, {}});
  std::vector<std::string> want;
  for (const auto& a : spec.axes) want.push_back(a.key);
  std::vector<std::string> got = keys, want_sorted = want;
  std::sort(got.begin(), got.end());
  std::sort(want_sorted.begin(), want_sorted.end());
  if (got != want_sorted)
    throw SweepError(loc + name + " gives " + key_list(keys) + " but point 0 gives " + key_list(want) +
                     ": every point must give the same keys");
  for (auto& a : spec.axes) a.values.push_back(scene_value(*t.get(a.key), loc, name + " key '" + a.key + "'"));
}

void read_points(const toml::node& n, SweepSpec& spec, const std::string& loc) {
  const toml::array* a = n.as_array();
  if (!a) throw SweepError(loc + "'sweep.points' must be an array of tables ([[sweep.points]])");
  if (a->empty()) throw SweepError(loc + "'sweep.points' is empty: a list sweep needs at least one point");
  for (size_t i = 0; i < a->size(); ++i) {
    const toml::table* t = (*a)[i].as_table();
    if (!t) throw SweepError(loc + "sweep point " + std::to_string(i) + " must be a table of axis values");
    read_point(*t, i, spec);
  }
}

void read_sweep(const toml::table& t, SweepSpec& spec) {
  const toml::node* points = nullptr;
  int64_t spaced_total = 0;
  for (const auto& [key, node] : in_file_order(t, &spec.lines, "sweep.")) {
    const std::string loc = at(spec, "sweep." + key);
    if (key == "mode") {
      auto m = node->value_exact<std::string>();
      if (!m) throw SweepError(loc + "'sweep.mode' = " + node_text(*node) + " must be a string");
      spec.mode = *m;
    } else if (key == "replicates") {
      spec.replicates = integer_field(*node, "replicates", loc);
    } else if (key == "points") {
      points = node;
    } else {
      check_axis_key(key, spec.preset, loc);
      spec.axes.push_back(read_axis(key, *node, loc, spaced_total));
    }
  }
  if (spec.mode == "list" && !spec.axes.empty())
    throw SweepError(at(spec, "sweep." + spec.axes[0].key) + "sweep axis '" + spec.axes[0].key +
                     "' is not allowed with mode = \"list\": give every value in [[sweep.points]]");
  if (spec.mode == "list" && !points)
    throw SweepError(at(spec, "sweep") + "mode = \"list\" needs [[sweep.points]] tables, one per point");
  if (points && spec.mode != "list")
    throw SweepError(at(spec, "sweep.points") + "[[sweep.points]] needs mode = \"list\" in [sweep] (mode is \"" +
                     spec.mode + "\")");
  if (points) read_points(*points, spec, at(spec, "sweep.points"));
}

Preset read_preset(const toml::table& t, const SweepSpec& spec) {
  const toml::node* n = t.get("preset");
  if (!n) throw SweepError(at(spec, "scene") + "[scene] key 'preset' is missing: " + preset_choices());
  const std::string loc = at(spec, "scene.preset");
  const auto name = n->value_exact<std::string>();
  if (!name) throw SweepError(loc + "scene key 'preset' must be a string: " + preset_choices());
  for (Preset p : all_presets())
    if (*name == preset_name(p)) return p;
  throw SweepError(loc + "scene key 'preset' = \"" + cut_for_message(*name) + "\" is not allowed: " + preset_choices());
}

void read_scene(const toml::table& t, SweepSpec& spec) {
  const auto entries = in_file_order(t, &spec.lines, "scene.");
  spec.preset = read_preset(t, spec);
  for (const auto& [key, node] : entries) {
    if (key == "preset") continue;
    const std::string loc = at(spec, "scene." + key);
    check_scene_key(key, spec.preset, loc, "in [scene]");
    spec.base[key] = scene_value(*node, loc, "scene key '" + key + "'");
  }
}

const toml::table& table_field(const toml::node& n, const std::string& key, const std::string& loc) {
  const toml::table* t = n.as_table();
  if (!t) throw SweepError(loc + "'" + key + "' must be a table ([" + key + "])");
  return *t;
}

void read_top(const toml::table& tbl, SweepSpec& spec) {
  const toml::table* scene = nullptr;
  const toml::table* sweep = nullptr;
  for (const auto& [key, node] : in_file_order(tbl, &spec.lines, "")) {
    const std::string loc = at(spec, key);
    if (key == "name") {
      auto s = node->value_exact<std::string>();
      if (!s) throw SweepError(loc + "'name' = " + node_text(*node) + " has the wrong type: expected a string");
      spec.name = *s;
    } else if (key == "max_attempts") {
      spec.max_attempts = integer_field(*node, key, loc);
    } else if (key == "priority") {
      spec.priority = integer_field(*node, key, loc);
    } else if (key == "checkpoint_every") {
      const auto v = number_of(*node);  // integers too, however large (value<double> refuses inexact ones)
      if (!v)
        throw SweepError(loc + "'checkpoint_every' = " + node_text(*node) + " has the wrong type: expected a number of minutes");
      spec.checkpoint_every_min = *v;
    } else if (key == "reuse") {
      const auto v = node->value_exact<bool>();
      if (!v) throw SweepError(loc + "'reuse' = " + node_text(*node) + " has the wrong type: expected true or false");
      spec.reuse = *v;
    } else if (key == "start_from") {
      const auto v = node->value_exact<std::string>();
      if (!v)
        throw SweepError(loc + "'start_from' = " + node_text(*node) +
                         " has the wrong type: expected a stored job, \"sweeps/{sweep}/jobs/{job}\"");
      spec.start_from = *v;
    } else if (key == "scene") {
      scene = &table_field(*node, key, loc);
    } else if (key == "sweep") {
      sweep = &table_field(*node, key, loc);
    } else {
      throw SweepError(loc + "unknown top-level key '" + key +
                       "' (a sweep file has: name, max_attempts, priority, checkpoint_every, reuse, start_from, [scene], [sweep]; scene keys go in [scene])");
    }
  }
  if (!tbl.contains("name")) throw SweepError(where(spec.source, 0) + "'name' is missing: name the sweep, e.g. name = \"bond-scan\"");
  if (!scene) throw SweepError(where(spec.source, 0) + "[scene] is missing: the base scene, with its preset");
  read_scene(*scene, spec);  // first: the preset decides which axes apply
  if (sweep) read_sweep(*sweep, spec);
}

// ---- checks shared by parsed and hand-built specs ------------------------

void check_field(int64_t v, const std::string& key, int64_t lo, int64_t hi, const std::string& loc) {
  if (v < lo || v > hi)
    throw SweepError(loc + "'" + key + "' = " + std::to_string(v) + " is out of range: allowed " + std::to_string(lo) +
                     " <= " + key + " <= " + std::to_string(hi));
}

void check_checkpoint_every(const SweepSpec& spec) {
  const double v = spec.checkpoint_every_min;
  if (v == 0.0 || (v >= kCheckpointEveryMinMin && v <= kCheckpointEveryMaxMin)) return;
  throw SweepError(at(spec, "checkpoint_every") + "'checkpoint_every' = " + real_text(v) +
                   " is out of range: allowed 0 (no checkpoints) or " + real_text(kCheckpointEveryMinMin) +
                   " <= checkpoint_every <= " + real_text(kCheckpointEveryMaxMin) + " (minutes)");
}

void check_name(const SweepSpec& spec) {
  const std::string loc = at(spec, "name");
  if (spec.name.empty()) throw SweepError(loc + "'name' is empty: name the sweep, e.g. name = \"bond-scan\"");
  if (spec.name.size() > kNameMaxBytes)
    throw SweepError(loc + "'name' is " + std::to_string(spec.name.size()) + " bytes long: allowed at most " +
                     std::to_string(kNameMaxBytes));
  for (unsigned char c : spec.name)
    if (c < 0x20 || c == 0x7f) throw SweepError(loc + "'name' contains a control character");
}

// The axis's line; list-mode axes come from the points, so point 0.
std::string axis_at(const SweepSpec& spec, const SweepAxis& a) {
  return at(spec, spec.mode == "list" ? "sweep.points.0" : "sweep." + a.key);
}

void check_axes(const SweepSpec& spec) {
  std::set<std::string> seen;
  for (const auto& a : spec.axes) {
    const std::string loc = axis_at(spec, a);
    check_axis_key(a.key, spec.preset, loc);
    if (!seen.insert(a.key).second) throw SweepError(loc + "sweep axis '" + a.key + "' is given twice");
    if (a.values.empty()) throw SweepError(loc + "sweep axis '" + a.key + "' is empty");
  }
  if (spec.mode == "cartesian") return;
  for (const auto& a : spec.axes)
    if (a.values.size() != spec.axes[0].values.size())
      throw SweepError(axis_at(spec, a) + spec.mode + " axes must have equal lengths: '" + spec.axes[0].key +
                       "' has " + std::to_string(spec.axes[0].values.size()) + " values, '" + a.key + "' has " +
                       std::to_string(a.values.size()));
}

// start_from names a stored job ("sweeps/3/jobs/0"). Its replicates differ
// by branch_seed, the kick at the branch point (nothing after the checkpoint
// depends on the seed): presets without that key have one replicate.
void check_start_from(const SweepSpec& spec) {
  if (spec.start_from.empty()) return;
  const std::string loc = at(spec, "start_from");
  int64_t sweep = 0, job = 0;
  if (!parse_start_from(spec.start_from, &sweep, &job))
    throw SweepError(loc + "'start_from' = \"" + cut_for_message(spec.start_from) +
                     "\" is not a stored job: expected \"sweeps/{sweep}/jobs/{job}\", e.g. \"sweeps/3/jobs/0\"");
  const SceneKeySpec* kick = find_scene_key("branch_seed");
  if (spec.replicates > 1 && !(kick && applies(*kick, spec.preset)))
    throw SweepError(at(spec, "sweep.replicates") + "'replicates' = " + std::to_string(spec.replicates) +
                     " with start_from: the replicates of a branch differ only by branch_seed, which preset " +
                     preset_name(spec.preset) + " has not (nothing after the checkpoint depends on the seed); give "
                     "replicates = 1");
}

void check_spec(const SweepSpec& spec) {
  check_name(spec);
  check_start_from(spec);
  check_field(spec.max_attempts, "max_attempts", kMaxAttemptsMin, kMaxAttemptsMax, at(spec, "max_attempts"));
  check_field(spec.priority, "priority", kPriorityMin, kPriorityMax, at(spec, "priority"));
  check_checkpoint_every(spec);
  check_field(spec.replicates, "replicates", kReplicatesMin, kReplicatesMax, at(spec, "sweep.replicates"));
  if (std::find(std::begin(kModes), std::end(kModes), spec.mode) == std::end(kModes))
    throw SweepError(at(spec, "sweep.mode") + "'sweep.mode' = \"" + spec.mode +
                     "\" is not allowed: one of \"cartesian\" \"zip\" \"list\"");
  for (const auto& [key, value] : spec.base) {
    if (key == "preset") throw SweepError(at(spec, "scene.preset") + "base scene values must not hold 'preset'");
    check_scene_key(key, spec.preset, at(spec, "scene." + key), "in [scene]");
  }
  check_axes(spec);
}

// ---- counting and expanding ----------------------------------------------

int64_t saturating_mul(int64_t a, int64_t b) {
  return (a != 0 && b > kInt64Max / a) ? kInt64Max : a * b;
}

int64_t point_count(const SweepSpec& spec) {
  if (spec.axes.empty()) return 1;
  if (spec.mode != "cartesian") return static_cast<int64_t>(spec.axes[0].values.size());
  int64_t n = 1;
  for (const auto& a : spec.axes) n = saturating_mul(n, static_cast<int64_t>(a.values.size()));
  return n;
}

// Axis values of point p (cartesian: the last axis varies fastest).
std::vector<std::pair<std::string, SceneValue>> point_values(const SweepSpec& spec, int64_t p) {
  std::vector<std::pair<std::string, SceneValue>> out(spec.axes.size());
  for (size_t k = spec.axes.size(); k-- > 0;) {
    const auto& a = spec.axes[k];
    const auto len = static_cast<int64_t>(a.values.size());
    const int64_t i = spec.mode == "cartesian" ? p % len : p;
    if (spec.mode == "cartesian") p /= len;
    out[k] = {a.key, a.values[static_cast<size_t>(i)]};
  }
  return out;
}

std::string describe_point(int64_t p, const std::vector<std::pair<std::string, SceneValue>>& values) {
  if (values.empty()) return "base scene";
  std::string out = "sweep point " + std::to_string(p) + " (";
  for (size_t k = 0; k < values.size(); ++k)
    out += (k ? ", " : "") + values[k].first + " = " + value_text(values[k].second);
  return out + ")";
}

// Which line to blame for a scene the solver refused: the first axis, then
// the first base key, that the solver's message names; else the table.
std::string blame(const SweepSpec& spec, int64_t p, const std::string& msg) {
  const auto named = [&](const std::string& key) { return msg.find("'" + key + "'") != std::string::npos; };
  const std::string point_key = "sweep.points." + std::to_string(p);
  for (const auto& a : spec.axes)
    if (named(a.key)) return at(spec, spec.mode == "list" ? point_key : "sweep." + a.key);
  for (const auto& [key, value] : spec.base)
    if (named(key)) return at(spec, "scene." + key);
  if (spec.axes.empty()) return at(spec, "scene");
  return at(spec, spec.mode == "list" ? point_key : "sweep");
}

// The solver's own validation (what wetbed-worker refuses with exit 3).
// The key that tells a point's replicates apart: seed, or for a branch
// (start_from) branch_seed, since the checkpoint fixes where the seed placed
// the particles.
const char* replicate_key(const SweepSpec& spec) { return spec.start_from.empty() ? "seed" : "branch_seed"; }

Scene validated_scene(const SweepSpec& spec, int64_t p, const std::vector<std::pair<std::string, SceneValue>>& values,
                      const std::optional<int64_t>& replicate_value) {
  std::map<std::string, SceneValue> given = spec.base;
  for (const auto& [key, value] : values) given[key] = value;
  if (replicate_value) given[replicate_key(spec)] = *replicate_value;
  Scene scene;
  try {
    scene = make_scene(spec.preset, given);
  } catch (const SceneError& e) {
    throw SweepError(blame(spec, p, e.what()) + describe_point(p, values) + ": " + e.what());
  }
  // The kick happens at a branch point (wetbed-worker refuses it too).
  if (spec.start_from.empty() && scene.has("branch_seed") && scene.integer("branch_seed") != 0) {
    const std::string msg = branch_seed_without_checkpoint(scene.integer("branch_seed"));
    throw SweepError(blame(spec, p, msg) + describe_point(p, values) + ": " + msg);
  }
  return scene;
}

SweepJob make_job(const SweepSpec& spec, int64_t index, int64_t replicate, Scene scene) {
  SweepJob job;
  job.index = index;
  job.replicate = replicate;
  for (const auto& a : spec.axes) job.point[a.key] = scene.values.at(a.key);
  if (spec.replicates > 1) job.point[replicate_key(spec)] = scene.values.at(replicate_key(spec));
  job.scene_toml = scene.to_toml();
  job.scene_hash = scene_hash(job.scene_toml);
  job.estimate = estimate_resources(scene);
  job.scene = std::move(scene);
  return job;
}

// The first job above the memory limit, named by its index and point.
void check_job_memory(const SweepSpec& spec, const SweepJob& job, int64_t p,
                      const std::vector<std::pair<std::string, SceneValue>>& values, int64_t max_job_bytes) {
  if (job.estimate.bytes <= max_job_bytes) return;
  throw JobTooLarge(at(spec, spec.axes.empty() ? "scene" : spec.mode == "list" ? "sweep.points." + std::to_string(p)
                                                                                : "sweep") +
                    "job " + std::to_string(job.index) + " (" + describe_point(p, values) + ") needs " +
                    describe(job.estimate) + " of memory (" + std::to_string(job.estimate.bytes) +
                    " bytes, the solver's estimate), more than the server's limit of " + format_bytes(max_job_bytes) +
                    " (" + std::to_string(max_job_bytes) + " bytes, wetbed-server --max-job-memory)");
}

std::string too_large_message(const SweepSpec& spec, int64_t jobs, int64_t max_jobs) {
  std::string shape;
  if (spec.mode == "cartesian")
    for (const auto& a : spec.axes) shape += (shape.empty() ? "" : " x ") + std::to_string(a.values.size());
  else
    shape = std::to_string(point_count(spec));
  if (shape.empty()) shape = "1";
  const std::string count = jobs == kInt64Max ? "more than 9.2e18" : std::to_string(jobs);
  return at(spec, "sweep") + "the sweep expands to " + count + " jobs (" + shape + " points x " +
         std::to_string(spec.replicates) + (spec.replicates == 1 ? " replicate" : " replicates") + "), more than the limit of " + std::to_string(max_jobs) +
         " jobs per sweep";
}

}  // namespace

SweepSpec parse_sweep(const std::string& text, const std::string& source) {
  // Before toml++, which recurses per dotted part and nested value.
  if (const auto breach = find_toml_limit_breach(text)) throw SweepError(where(source, breach->line) + breach->what);
  toml::table tbl;
  try {
    tbl = toml::parse(text, source);
  } catch (const toml::parse_error& e) {
    const auto& b = e.source().begin;
    throw SweepError(source + ":" + std::to_string(b.line) + ":" + std::to_string(b.column) +
                     ": TOML syntax error: " + std::string(e.description()));
  }
  SweepSpec spec;
  spec.source = source;
  read_top(tbl, spec);
  check_spec(spec);
  return spec;
}

SweepSpec load_sweep_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw SweepError(path + ": cannot open sweep file");
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_sweep(ss.str(), path);
}

int64_t sweep_job_count(const SweepSpec& spec) {
  check_spec(spec);
  return saturating_mul(point_count(spec), spec.replicates);
}

std::vector<SweepJob> expand_sweep(const SweepSpec& spec, int64_t max_jobs, int64_t max_job_bytes) {
  const int64_t jobs = sweep_job_count(spec);
  if (jobs > max_jobs) throw SweepTooLarge(too_large_message(spec, jobs, max_jobs));
  std::vector<SweepJob> out;
  out.reserve(static_cast<size_t>(jobs));
  const int64_t points = point_count(spec);
  for (int64_t p = 0; p < points; ++p) {
    const auto values = point_values(spec, p);
    Scene first = validated_scene(spec, p, values, std::nullopt);
    // Replicate 0 is the point as given; r > 0 derive theirs from it.
    // (With start_from and replicates > 1 the preset has branch_seed: check_start_from.)
    const int64_t seed = spec.replicates > 1 ? first.integer(replicate_key(spec)) : 0;
    out.push_back(make_job(spec, p * spec.replicates, 0, std::move(first)));
    check_job_memory(spec, out.back(), p, values, max_job_bytes);
    for (int64_t r = 1; r < spec.replicates; ++r) {
      out.push_back(make_job(spec, p * spec.replicates + r, r, validated_scene(spec, p, values, replicate_seed(seed, r))));
      check_job_memory(spec, out.back(), p, values, max_job_bytes);
    }
  }
  return out;
}

bool parse_start_from(const std::string& name, int64_t* sweep, int64_t* job) {
  const auto number = [&](size_t& at, int64_t* out, int64_t least) {
    const auto r = std::from_chars(name.data() + at, name.data() + name.size(), *out);
    if (r.ec != std::errc() || r.ptr == name.data() + at || *out < least) return false;
    if (name[at] == '0' && r.ptr - (name.data() + at) > 1) return false;  // no leading zeros: one name per job
    at = static_cast<size_t>(r.ptr - name.data());
    return true;
  };
  size_t at = 0;
  if (name.rfind("sweeps/", 0) != 0) return false;
  at = 7;
  if (!number(at, sweep, 1)) return false;
  if (name.compare(at, 6, "/jobs/") != 0) return false;
  at += 6;
  if (at >= name.size() || name[at] == '+' || name[at] == '-' || !number(at, job, 0)) return false;
  return at == name.size();
}

}  // namespace wetbed
