#include "wetbed/scene/scene.hpp"

#include <algorithm>
#include <charconv>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <numbers>
#include <sstream>
#include <toml++/toml.h>
#include <unistd.h>

#include "wetbed/core/errors.hpp"
#include "wetbed/core/message_text.hpp"
#include "wetbed/coupling/drag.hpp"
#include "wetbed/io/build_info.hpp"
#include "wetbed/scene/toml_limits.hpp"
#include "wetbed/sha256.hpp"

namespace wetbed {
namespace {

// A value as typed back: the shortest text that reads as the same double
// (0.6000001, not the 0.6 that six significant digits would show).
std::string exact_text(double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}

constexpr double kBig = 1e300;
const std::vector<Preset> kAll = {Preset::BinaryCollision, Preset::HomogeneousCooling, Preset::Sedimentation,
                                  Preset::Fluidized};
const std::vector<Preset> kBinary = {Preset::BinaryCollision};
const std::vector<Preset> kCooling = {Preset::HomogeneousCooling};
const std::vector<Preset> kDemOnly = {Preset::BinaryCollision, Preset::HomogeneousCooling};
const std::vector<Preset> kGas = {Preset::Sedimentation, Preset::Fluidized};
const std::vector<Preset> kFluidized = {Preset::Fluidized};
const std::vector<Preset> kPhi = {Preset::HomogeneousCooling, Preset::Fluidized};

SceneKeySpec real_key(std::string name, std::string units, std::string desc, double lo, double hi,
                      bool lo_open, std::vector<Preset> presets = kAll) {
  SceneKeySpec s;
  s.name = std::move(name);
  s.kind = ValueKind::Real;
  s.units = std::move(units);
  s.description = std::move(desc);
  s.min = lo;
  s.max = hi;
  s.min_open = lo_open;
  s.presets = std::move(presets);
  return s;
}
SceneKeySpec int_key(std::string name, std::string units, std::string desc, double lo, double hi,
                     std::vector<Preset> presets = kAll) {
  SceneKeySpec s = real_key(std::move(name), std::move(units), std::move(desc), lo, hi, false, std::move(presets));
  s.kind = ValueKind::Int;
  return s;
}
SceneKeySpec bool_key(std::string name, std::string desc, std::vector<Preset> presets = kAll) {
  SceneKeySpec s;
  s.name = std::move(name);
  s.kind = ValueKind::Bool;
  s.description = std::move(desc);
  s.presets = std::move(presets);
  return s;
}
SceneKeySpec text_key(std::string name, std::string desc, std::vector<std::string> choices,
                      std::vector<Preset> presets = kAll) {
  SceneKeySpec s;
  s.name = std::move(name);
  s.kind = ValueKind::Text;
  s.description = std::move(desc);
  s.choices = std::move(choices);
  s.presets = std::move(presets);
  return s;
}

// drag_law's choices: every law's name, the default first.
std::vector<std::string> drag_law_names() {
  std::vector<std::string> names;
  for (const DragLaw law : kDragLaws) names.emplace_back(drag_law_name(law));
  return names;
}

SceneKeySpec vec_key(std::string name, std::string units, std::string desc, double lo, double hi,
                     std::vector<Preset> presets = kAll) {
  SceneKeySpec s = real_key(std::move(name), std::move(units), std::move(desc), lo, hi, false, std::move(presets));
  s.kind = ValueKind::Vector;
  return s;
}

std::vector<SceneKeySpec> build_schema() {
  std::vector<SceneKeySpec> k;
  k.push_back(text_key("preset", "which scene to run",
                       {"binary-collision", "homogeneous-cooling", "sedimentation", "fluidized"}));
  // Box (Table 1 names).
  k.push_back(real_key("Lx", "m", "periodic box length along x", 0, 100, true));
  k.push_back(real_key("Ly", "m", "periodic box length along y (vertical)", 0, 100, true));
  k.push_back(real_key("Lz", "m", "periodic box length along z", 0, 100, true));
  // Particles and contacts (Table 1).
  k.push_back(real_key("dp", "m", "particle diameter", 0, 0.1, true));
  k.push_back(real_key("rho_p", "kg/m^3", "particle density", 0, 1e5, true));
  k.push_back(real_key("kn", "kg/s^2", "normal spring constant", 0, 1e9, true));
  k.push_back(real_key("gamma_n", "kg/s", "normal damping coefficient", 0, 1e3, false));
  k.push_back(real_key("kt", "kg/s^2", "tangential spring constant", 0, 1e9, false));
  k.push_back(real_key("gamma_t", "kg/s", "tangential damping coefficient", 0, 1e3, false));
  k.push_back(real_key("mu_pp", "1", "particle-particle friction coefficient", 0, 10, false));
  k.push_back(bool_key("friction", "tangential contact forces on (false compiles the frictionless kernel)"));
  k.push_back(real_key("g", "m/s^2", "gravity magnitude (acts along -y when `gravity` is on; also sets gamma from Bo)",
                       0, 1000, false));
  k.push_back(bool_key("gravity", "apply gravity along -y (gas presets always have it)", kDemOnly));
  k.push_back(real_key("dt_p", "s", "particle time step", 0, 1, true));
  k.push_back(bool_key("allow_large_dt", "accept dt_p above 1/10 of the collision time"));
  k.push_back(real_key("neighbor_skin_over_dp", "1", "Verlet skin over dp", 0, 2, true));
  // Liquid (docs/model.md section 2).
  k.push_back(real_key("Bo", "1", "granular Bond number 6 gamma / (dp^2 rho_p g); 0 = dry", 0, 1e6, false));
  k.push_back(real_key("Lambda", "1", "liquid loading V_bridge / V_p (LT: initial free liquid / V_p)", 0, 0.5, false));
  k.push_back(real_key("theta", "rad", "contact angle", 0, std::numbers::pi / 2, false));
  k.push_back(text_key("liquid_model", "clbv: constant bridge volume; lt: liquid transfer (Shi & McCarthy)",
                       {"clbv", "lt"}));
  k.push_back(text_key("bridge_law", "capillary force law", {"mikami", "willett"}));
  k.push_back(text_key("mikami_coefficients",
                       "study: B, C as printed in the study (natural log); public: the ln V coefficients divided by "
                       "ln 10, as public codes use",
                       {"study", "public"}));
  // Run control.
  k.push_back(real_key("t_end", "s", "simulated time to run (hard limit)", 0, 1e6, true));
  k.push_back(int_key("seed", "1", "random seed", 0, 9.2e18));
  k.push_back(int_key("output_every", "steps", "particle steps between time-series samples", 1, 1e9));
  // Replicates of a branch (docs/model.md, "Replicates of a branch").
  k.push_back(int_key("branch_seed", "1",
                      "seed of the velocity kick at the branch point, so that replicates branched from one checkpoint "
                      "differ (0: no kick; needs a restart from a checkpoint)",
                      0, 9.2e18, kFluidized));
  k.push_back(real_key("branch_kick", "1",
                       "rms per component of the branch_seed kick, over v_t (the kick's mean is removed: the "
                       "particles' momentum stays)",
                       0, 1e-2, true, kFluidized));
  // Gas and coupling (docs/model.md section 3; gas presets).
  k.push_back(int_key("Nx", "cells", "fluid cells along x", 1, 4096, kGas));
  k.push_back(int_key("Ny", "cells", "fluid cells along y (vertical)", 1, 4096, kGas));
  k.push_back(int_key("Nz", "cells", "fluid cells along z", 1, 4096, kGas));
  k.push_back(real_key("cell_size", "m",
                       "cubic fluid cell edge; when given, the box is Nx x Ny x Nz cells and Lx, Ly, Lz must not be "
                       "given (0: cells from the box, Lx / Nx)",
                       0, 1, false, kGas));
  k.push_back(real_key("rho_g", "kg/m^3", "gas density", 0, 1e4, true, kGas));
  k.push_back(real_key("mu_g", "Pa s", "gas dynamic viscosity", 0, 10, true, kGas));
  k.push_back(real_key("dt_g", "s", "fluid time step (a whole multiple of dt_p)", 0, 1, true, kGas));
  k.push_back(text_key("drag_law", "gas-particle drag law", drag_law_names(), kGas));
  k.push_back(text_key("coupling",
                       "two-way: the gas feels the particles; one-way: it does not (and G = rho_g g, so a particle "
                       "settles in quiescent gas)",
                       {"two-way", "one-way"}, kGas));
  k.push_back(real_key("pressure_tol", "1", "relative residual of the pressure equation", 0, 1e-2, true, kGas));
  k.push_back(real_key("phi_max", "1", "deposited solids fraction is clamped below this", 0.3, 0.74, false, kGas));
  // Coarse-grid drag correction (docs/model.md section 4).
  k.push_back(text_key("drag_correction",
                       "none; dry-filtered: drag times H_dry(phi) = 1 - 1.2 phi - 6.6 phi^2 + 17 phi^3 (the study's "
                       "9.2 dp filter); wet-filtered: times c_wet H_dry",
                       {"none", "dry-filtered", "wet-filtered"}, kGas));
  k.push_back(real_key("c_wet", "1", "wet correction factor: H_wet = c_wet H_dry", 0, 10, true, kGas));
  k.push_back(bool_key("bridges",
                       "liquid bridges on (false with Bo, Lambda and wet-filtered: the study's dry system with wet "
                       "filtered drag)",
                       kGas));
  // Analysis (docs/model.md section 4).
  k.push_back(real_key("sem_tol", "1",
                       "stop once steady, not drifting, and the standard error of the mean slip / v_t is below this "
                       "(0: run to t_end)",
                       0, 1, false, kGas));
  k.push_back(real_key("sem_min_time", "s",
                       "sem_tol stops the run no earlier than this simulated time (0: as soon as the tolerance is "
                       "met); guards against a stop inside a slow transient such as wet agglomeration",
                       0, 1e6, false, kGas));
  k.push_back(text_key("filter_cells", "filter sizes k (odd cells, space separated) of the filtered drag analysis; "
                       "empty: no filtering", {}, kGas));
  k.push_back(real_key("filter_phi_bin", "1", "filtered phi bin width", 0, 0.7, true, kGas));
  k.push_back(real_key("filter_every", "s", "simulated time between filtered-drag samples", 0, 1e6, true, kGas));
  k.push_back(real_key("agglomerate_every", "s",
                       "simulated time between agglomerate samples (0: the relaxation time v_t / g)", 0, 1e6, false,
                       kGas));
  k.push_back(real_key("snapshot_every", "s",
                       "simulated time between snapshots (particles, bridges, fields; 0: none)", 0, 1e6, false, kGas));
  // binary-collision.
  k.push_back(real_key("normal_speed", "m/s", "relative approach speed of the pair", 0, 100, false, kBinary));
  k.push_back(real_key("tangential_speed", "m/s", "relative sliding speed of the pair (along y)", 0, 100, false,
                       kBinary));
  k.push_back(vec_key("spin_a", "rad/s", "initial angular velocity of particle 0", -1e7, 1e7, kBinary));
  k.push_back(vec_key("spin_b", "rad/s", "initial angular velocity of particle 1", -1e7, 1e7, kBinary));
  k.push_back(real_key("initial_gap_over_dp", "1", "initial surface gap over dp", 0, 10, true, kBinary));
  // homogeneous-cooling.
  k.push_back(real_key("phi", "1", "solid volume fraction (N_p = round(phi V_box / V_p))", 0, 0.6, true, kPhi));
  k.push_back(real_key("rms_velocity", "m/s", "initial rms velocity per component", 0, 100, false, kCooling));
  return k;
}

// Defaults per preset (Table 1 unless noted).
SceneValue default_value(const std::string& key, Preset p) {
  const bool binary = p == Preset::BinaryCollision;
  static const std::map<std::string, SceneValue> common = {
      {"dp", 1.45e-4},        {"rho_p", 1600.0},          {"kn", 2.05},           {"gamma_n", 3.43e-6},
      {"kt", 0.586},          {"gamma_t", 3.43e-6},       {"mu_pp", 0.5},         {"friction", true},
      {"g", 9.81},            {"gravity", false},         {"dt_p", 1e-6},         {"allow_large_dt", false},
      {"neighbor_skin_over_dp", 0.25},
      {"Bo", 0.0},            {"Lambda", 0.0},            {"theta", 0.0},         {"liquid_model", std::string("clbv")},
      {"bridge_law", std::string("mikami")},              {"mikami_coefficients", std::string("study")},
      {"seed", int64_t{1}},   {"branch_seed", int64_t{0}}, {"branch_kick", 1e-6}, {"normal_speed", 0.1},      {"tangential_speed", 0.0},
      {"spin_a", Vec3{}},     {"spin_b", Vec3{}},         {"initial_gap_over_dp", 0.01},
      {"phi", 0.05},          {"rms_velocity", 0.1},
  };
  static const std::map<std::string, SceneValue> gas = {
      {"Nx", int64_t{18}},   {"Ny", int64_t{72}},    {"Nz", int64_t{18}},  {"cell_size", 0.0},
      {"rho_g", 2.28},       {"mu_g", 2.5e-5},       {"dt_g", 1e-5},       {"drag_law", std::string(drag_law_name(kDragLaws[0]))},
      {"coupling", std::string("two-way")},          {"pressure_tol", 1e-8}, {"phi_max", 0.64},
      {"drag_correction", std::string("none")},      {"c_wet", 1.0},       {"bridges", true},
      {"sem_tol", 0.0},      {"sem_min_time", 0.0}, {"filter_cells", std::string("3 5 7 9")},     {"filter_phi_bin", 0.025},
      {"filter_every", 0.01}, {"agglomerate_every", 0.0},                  {"snapshot_every", 0.0},
  };
  const bool sedimentation = p == Preset::Sedimentation;
  if (key == "preset") return std::string(preset_name(p));
  if (auto it = gas.find(key); it != gas.end()) {
    // Sedimentation: one particle in a 48 dp cube of 4^3 cells (12 dp each).
    if (sedimentation && (key == "Nx" || key == "Ny" || key == "Nz")) return int64_t{4};
    return it->second;
  }
  // The pair needs room only for itself: a 3 mm cube (about 20 dp).
  if (sedimentation && (key == "Lx" || key == "Ly" || key == "Lz")) return 48 * 1.45e-4;
  if (key == "Lx" || key == "Lz") return binary ? 0.003 : 0.008;
  if (key == "Ly") return binary ? 0.003 : 0.032;
  if (key == "t_end") return binary ? 0.004 : sedimentation ? 0.4 : p == Preset::Fluidized ? 0.5 : 0.01;
  if (key == "output_every") return binary ? int64_t{1} : has_gas(p) ? int64_t{1000} : int64_t{100};
  return common.at(key);
}

// 17 significant digits round-trip exactly (the canonical scene text);
// fewer read better for people (0.003 rather than 0.0030000000000000001).
std::string format_real(double v, int digits = 17) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*g", digits, v);
  std::string s = buf;
  // Keep it a TOML float.
  if (s.find_first_of(".eEn") == std::string::npos) s += ".0";
  return s;
}

std::string format_value(const SceneValue& v, int digits = 17) {
  struct V {
    int digits;
    std::string operator()(bool b) const { return b ? "true" : "false"; }
    std::string operator()(int64_t i) const { return std::to_string(i); }
    std::string operator()(double d) const { return format_real(d, digits); }
    std::string operator()(const std::string& s) const { return "\"" + s + "\""; }
    std::string operator()(const Vec3& a) const {
      return "[" + format_real(a.x, digits) + ", " + format_real(a.y, digits) + ", " + format_real(a.z, digits) + "]";
    }
  };
  return std::visit(V{digits}, v);
}

std::string range_text(const SceneKeySpec& s) {
  std::ostringstream o;
  if (s.kind == ValueKind::Text && s.choices.empty()) return "a string";
  if (s.kind == ValueKind::Text) {
    o << "one of";
    for (const auto& c : s.choices) o << " \"" << c << "\"";
    return o.str();
  }
  if (s.kind == ValueKind::Bool) return "true or false";
  const auto num = [&](double v) {
    if (s.kind == ValueKind::Int) return std::to_string(static_cast<int64_t>(v));
    std::ostringstream t;
    t << v;
    return t.str();
  };
  o << "allowed " << num(s.min) << (s.min_open ? " < " : " <= ") << s.name << " <= " << num(s.max);
  if (!s.units.empty() && s.units != "1") o << " " << s.units;
  return o.str();
}

std::string where(const std::string& source, int64_t line) {
  return line > 0 ? source + ":" + std::to_string(line) + ": " : source + ": ";
}

void check_range(const SceneKeySpec& s, double v, const std::string& at) {
  const bool ok = std::isfinite(v) && (s.min_open ? v > s.min : v >= s.min) && v <= s.max;
  if (!ok) {
    std::ostringstream o;
    o << at << "scene key '" << s.name << "' = " << exact_text(v) << " is out of range: " << range_text(s);
    throw SceneError(o.str());
  }
}

bool applies(const SceneKeySpec& s, Preset p) {
  return std::find(s.presets.begin(), s.presets.end(), p) != s.presets.end();
}

// Validates one value against its spec; converts TOML integers given for real
// keys. `line` <= 0 when the value does not come from a file.
SceneValue check_value(const SceneKeySpec& s, const SceneValue& raw, const std::string& at) {
  const auto type_error = [&](const char* want) {
    return SceneError(at + "scene key '" + s.name + "' = " + cut_for_message(format_value(raw)) + " has the wrong type: expected " +
                      want);
  };
  switch (s.kind) {
    case ValueKind::Bool:
      if (!std::holds_alternative<bool>(raw)) throw type_error("true or false");
      return raw;
    case ValueKind::Int: {
      int64_t v;
      if (const auto* i = std::get_if<int64_t>(&raw)) v = *i;
      else if (const auto* d = std::get_if<double>(&raw); d && std::floor(*d) == *d && std::abs(*d) < 9e18)
        v = static_cast<int64_t>(*d);
      else
        throw type_error("an integer");
      check_range(s, static_cast<double>(v), at);
      return v;
    }
    case ValueKind::Real: {
      double v;
      if (const auto* d = std::get_if<double>(&raw)) v = *d;
      else if (const auto* i = std::get_if<int64_t>(&raw)) v = static_cast<double>(*i);
      else
        throw type_error("a number");
      check_range(s, v, at);
      return v;
    }
    case ValueKind::Text: {
      const auto* t = std::get_if<std::string>(&raw);
      if (!t) throw type_error("a string");
      if (!s.choices.empty() && std::find(s.choices.begin(), s.choices.end(), *t) == s.choices.end())
        throw SceneError(at + "scene key '" + s.name + "' = \"" + cut_for_message(*t) + "\" is not allowed: " + range_text(s));
      return raw;
    }
    case ValueKind::Vector: {
      const auto* a = std::get_if<Vec3>(&raw);
      if (!a) throw type_error("an array of three numbers");
      for (int k = 0; k < 3; ++k) check_range(s, (*a)[k], at);
      return raw;
    }
  }
  return raw;
}

Preset preset_from_text(const std::string& t, const std::string& at) {
  for (Preset p : all_presets())
    if (t == preset_name(p)) return p;
  throw SceneError(at + "scene key 'preset' = \"" + cut_for_message(t) + "\" is not allowed: " +
                   range_text(*find_scene_key("preset")));
}

std::string applicable_keys(Preset p) {
  std::string out;
  for (const auto& s : scene_schema())
    if (applies(s, p)) out += (out.empty() ? "" : ", ") + s.name;
  return out;
}

// Cross-key rules that a single range cannot express.
void check_consistency(const Scene& sc) {
  const double Bo = sc.real("Bo"), Lambda = sc.real("Lambda");
  if (Bo > 0.0 && Lambda <= 0.0)
    throw SceneError("scene key 'Lambda' = 0 with Bo = " + format_real(Bo) +
                     ": a wet scene needs liquid, allowed 0 < Lambda <= 0.5 (or set Bo = 0 for a dry scene)");
  if (has_gas(sc.preset) && sc.real("g") <= 0.0)
    throw SceneError(std::string("scene key 'g' = 0 with preset ") + preset_name(sc.preset) +
                     ": the gas presets need gravity (allowed 0 < g <= 1000 m/s^2)");
  if (Bo > 0.0 && sc.real("g") <= 0.0)
    throw SceneError("scene key 'g' = 0 with Bo > 0: Bo = 6 gamma / (dp^2 rho_p g) needs g > 0");
}

// Gas presets: the box in metres or in cells, cubic cells that tile it, no
// cell smaller than a particle, dt_g a whole number of particle steps.
void resolve_grid(Scene& sc, const std::map<std::string, SceneValue>& given) {
  const char* box_keys[3] = {"Lx", "Ly", "Lz"};
  const char* cell_keys[3] = {"Nx", "Ny", "Nz"};
  const double cell = sc.real("cell_size");
  if (cell > 0.0) {
    // A box given as well must agree (the canonical scene text carries both,
    // so it has to parse back); otherwise the box follows the cells.
    for (int d = 0; d < 3; ++d) {
      const double from_cells = static_cast<double>(sc.integer(cell_keys[d])) * cell;
      if (given.count(box_keys[d]) && std::abs(sc.real(box_keys[d]) - from_cells) > 1e-12 * from_cells) {
        std::ostringstream o;
        o << "scene key '" << box_keys[d] << "' = " << exact_text(sc.real(box_keys[d]))
          << " m given together with cell_size: " << cell_keys[d] << " x cell_size = " << exact_text(from_cells)
          << " m; give the box either in metres (Lx, Ly, Lz) or in cells (cell_size with Nx, Ny, Nz), not both";
        throw SceneError(o.str());
      }
      sc.values[box_keys[d]] = from_cells;
    }
  }
  const double h = sc.real("Lx") / static_cast<double>(sc.integer("Nx"));
  for (int d = 1; d < 3; ++d) {
    const double hd = sc.real(box_keys[d]) / static_cast<double>(sc.integer(cell_keys[d]));
    if (std::abs(hd - h) > 1e-9 * h) {
      std::ostringstream o;
      o << "fluid cells must be cubic: " << box_keys[d] << " / " << cell_keys[d] << " = "
        << exact_text(sc.real(box_keys[d])) << " / " << sc.integer(cell_keys[d]) << " = " << exact_text(hd)
        << " m but Lx / Nx = " << exact_text(sc.real("Lx")) << " / " << sc.integer("Nx") << " = " << exact_text(h)
        << " m; choose Nx, Ny, Nz that divide the box in equal cubes (or give "
        << "cell_size and let the box follow)";
      throw SceneError(o.str());
    }
  }
  if (h < sc.real("dp")) {
    std::ostringstream o;
    o << "fluid cell edge " << h << " m is smaller than the particle diameter dp = " << sc.real("dp")
      << " m; volume averaging needs cells of at least one particle (use fewer cells, Nx <= "
      << static_cast<int64_t>(std::floor(sc.real("Lx") / sc.real("dp"))) << ")";
    throw SceneError(o.str());
  }
  const int64_t sub = substeps_for(sc.real("dt_g"), sc.real("dt_p"));  // refuses a dt_g that is no multiple
  if (sc.integer("output_every") % sub != 0) {
    std::ostringstream o;
    o << "scene key 'output_every' = " << sc.integer("output_every")
      << " particle steps is not a whole number of gas steps (dt_g / dt_p = " << sub << ")";
    throw SceneError(o.str());
  }
}

// Filter sizes must be odd and fit the grid. The default list keeps only the
// sizes that fit (a small test grid simply gets fewer filters); a given list
// is checked as given.
void check_filters(Scene& sc, bool given) {
  const int64_t nmin = std::min({sc.integer("Nx"), sc.integer("Ny"), sc.integer("Nz")});
  if (!given) {
    std::string kept;
    for (int k : sc.filter_cells())
      if (k <= nmin) kept += (kept.empty() ? "" : " ") + std::to_string(k);
    sc.values["filter_cells"] = kept;
  }
  const std::vector<int> ks = sc.filter_cells();
  for (int k : ks)
    if (k < 1 || k % 2 == 0 || k > nmin)
      throw SceneError("scene key 'filter_cells' = \"" + cut_for_message(sc.text("filter_cells")) + "\": filter size " +
                       std::to_string(k) + " is not allowed: odd sizes 1 <= k <= " + std::to_string(nmin) +
                       " (the smallest grid dimension)");
}

// ---- resources ---------------------------------------------------------------
//
// Bytes per item of the solver's data structures, as allocated (sizeof Vec3 =
// 24, int32 4, int64 8, float 4). The DEM engine (dem_system.hpp):
//   per particle: x_, v_, w_, x_next_, v_next_, w_next_, f_, t_, vec_scratch_
//     (9 Vec3 = 216); id_, index_of_id_, cell_, perm_, count_, int_scratch_
//     (6 int32 = 24); offset_, act_offset_ (2 int64 = 16); the rebuild's
//     scratch_list_ at its first stride of 16 int32 (64)                    = 320
//   coupled engines add drag_velocity_, start_offset_ (48), drag_coefficient_,
//     real_scratch_ (16)                                                   = 64
//   liquid transfer adds free_liquid_, liquid_next_, peek_give_, real_scratch_ = 32
//   per neighbour entry: partner_ (4), flags_, peek_flags_ (2), spring_ (24
//     with friction)                                                      = 30
//   liquid transfer adds bridge_ (law 32 + volume 8) and peek_volume_ (8) = 48
//   per entry with history (a contact or a bridge; at most
//     kActiveEntriesPerParticle = 6 per particle, a dense packing's
//     coordination number), the rebuild's act_partner_ (4) and act_hist_
//     (History: flags, spring, bridge: 32, with liquid transfer 72)       = 36 (76)
//   the cell grid of the rebuild: cell_start_, one int32 per cell of edge
//     dp + skin (the cut-off of a dry pair; wet cut-offs are longer, so fewer)
// The initial state (presets.cpp), alive while the engine is built:
//   ParticleInit position, velocity, angular_velocity (72 per particle) and,
//   for random insertion (phi <= 0.25), a std::vector<int32_t> (24) per cell
//   of edge dp plus the particle's index in it (4).
// The coupling (cfd_dem.hpp): per particle place_ (Place: 3 doubles, int32,
//   2 uint16 = 32), phi_at_ (8), slip_at_ (24)                            = 64
// The gas per cell (gas.hpp, gas_solver.cpp): eps_, u_[3], p_,
//   explicit_prev_[3], eps_new_, explicit_now_[3], ustar_[3], coef_[3],
//   mass_[3], div_, residual_ (23 doubles = 184); cells_ (GasCellState: 3 Vec3
//   + double = 80); plus_[3], minus_[3] (6 int32 = 24) and the same again in
//   the constructor's Neighbours (24); the spectral CG's r, p, q and the
//   solver's rhs, sol (5 doubles = 40); the coupling's exchange_ and the
//   constructor's ex0 (GasExchange: phi, beta, force = 40 each, 80) and
//   chunk_grid_ (8 chunks of one 64-byte DepositCell = 512)               = 944
//   the FFT preconditioner: real (float, 4 per cell), spec (complex<float>,
//     8) and inv_lambda_ (float, 4) per Fourier mode, (nx/2 + 1) ny nz modes
//   a filtered-drag sample's fields (phi, eps, grad p, eps u[3], filtered u[3],
//     two box-filter buffers: 11 doubles = 88)
// Output: per time-series sample 24 doubles (TimeSeries: 18 series, 3 of
// them Vec3) = 192, t_end / (dt_p output_every) + 1 samples; per snapshot
// (snapshot_every > 0, t_end / snapshot_every + 1 of them) per particle
// position, velocity, bridge_count (56) and its share of the bridge list (3
// bridges of a, b, volume = 72) = 128, per cell phi, gas_velocity, pressure
// (40); at the end (result /final, the last checkpoint, agglomerates and the
// filtered drag's particle copy) 256 per particle.
// Plus the process itself (code, libraries, thread stacks, HDF5 and FFTW):
// 32 MiB (a run of the two-particle binary-collision scene peaks at 23 MB).
namespace mem {
constexpr double kProcess = 32.0 * 1024 * 1024;
constexpr double kParticle = 320, kParticleCoupled = 64, kParticleLt = 32;
constexpr double kEntry = 30, kEntryLt = 48, kActiveEntry = 36, kActiveEntryLt = 40;
constexpr double kActiveEntriesPerParticle = 6;
constexpr double kDemCell = 4;
constexpr double kInitParticle = 72, kInsertionCell = 24, kInsertionParticle = 4;
constexpr double kCouplingParticle = 64;
constexpr double kGasCell = 944, kFftReal = 4, kFftMode = 12, kFilterCell = 88;
constexpr double kSample = 192, kSnapshotParticle = 128, kSnapshotCell = 40, kFinalParticle = 256;
}  // namespace mem

// Double counts, exact up to 2^53 and saturating beyond INT64_MAX when cast.
struct Counts {
  double particles = 0, cells = 0;
};

Counts count_items(const Scene& sc) {
  Counts c;
  switch (sc.preset) {
    case Preset::BinaryCollision: c.particles = 2; break;
    case Preset::Sedimentation: c.particles = 1; break;
    case Preset::HomogeneousCooling:
    case Preset::Fluidized: {
      const double dp = sc.real("dp");
      const double vp = std::numbers::pi / 6.0 * dp * dp * dp;
      c.particles = std::nearbyint(sc.real("phi") * sc.real("Lx") * sc.real("Ly") * sc.real("Lz") / vp);
      break;
    }
  }
  if (has_gas(sc.preset))
    c.cells = static_cast<double>(sc.integer("Nx")) * static_cast<double>(sc.integer("Ny")) *
              static_cast<double>(sc.integer("Nz"));
  return c;
}

int64_t saturate(double v) {
  if (!(v < 9.2e18)) return INT64_MAX;
  return v < 0 ? 0 : static_cast<int64_t>(v);
}

// More particles or cells than the solver can index: refused like any
// out-of-range value, naming the keys, the count and the limit.
void check_counts(const Scene& sc) {
  const Counts c = count_items(sc);
  if (c.particles > static_cast<double>(kMaxParticles)) {
    std::ostringstream o;
    o << "scene key 'phi' = " << exact_text(sc.real("phi")) << " in a box of " << exact_text(sc.real("Lx")) << " x "
      << exact_text(sc.real("Ly")) << " x " << exact_text(sc.real("Lz")) << " m with dp = " << exact_text(sc.real("dp"))
      << " m gives " << format_real(c.particles, 4) << " particles (N_p = round(phi V_box / V_p)); the solver "
      << "takes at most " << kMaxParticles << " (a smaller box or phi, or larger particles)";
    throw SceneError(o.str());
  }
  if (c.cells > static_cast<double>(kMaxCells)) {
    std::ostringstream o;
    o << "scene keys 'Nx' x 'Ny' x 'Nz' = " << sc.integer("Nx") << " x " << sc.integer("Ny") << " x "
      << sc.integer("Nz") << " = " << format_real(c.cells, 4) << " fluid cells; the solver takes at most " << kMaxCells;
    throw SceneError(o.str());
  }
}

Scene finish(Preset p, std::map<std::string, SceneValue> given) {
  Scene sc;
  sc.preset = p;
  for (const auto& s : scene_schema()) {
    if (!applies(s, p)) continue;
    auto it = given.find(s.name);
    sc.values[s.name] = it != given.end() ? it->second : default_value(s.name, p);
  }
  check_consistency(sc);
  if (has_gas(p)) {
    resolve_grid(sc, given);
    check_filters(sc, given.count("filter_cells") != 0);
  }
  check_counts(sc);
  return sc;
}

// The particle time step against the collision time: dt_p > t_c / 10 is
// refused unless allow_large_dt is set. Checked once every key is valid
// (t_c comes from kn, gamma_n, dp, rho_p), so its message names the limit.
void check_time_step(const Scene& sc) {
  const double tc = collision_time(sc.material());
  const double dt = sc.real("dt_p");
  const double limit = tc / 10.0;
  if (dt > limit && !sc.flag("allow_large_dt")) {
    std::ostringstream o;
    o << "scene key 'dt_p' = " << dt << " s is above the stability limit: the collision time is " << tc
      << " s, so dt_p must be <= t_c / 10 = " << limit
      << " s (set allow_large_dt = true to run anyway)";
    throw SceneError(o.str());
  }
}

}  // namespace

const char* preset_name(Preset p) {
  switch (p) {
    case Preset::BinaryCollision: return "binary-collision";
    case Preset::HomogeneousCooling: return "homogeneous-cooling";
    case Preset::Sedimentation: return "sedimentation";
    case Preset::Fluidized: return "fluidized";
  }
  return "?";
}

bool has_checkpoints(Preset p) { return p != Preset::BinaryCollision; }

bool has_gas(Preset p) { return p == Preset::Sedimentation || p == Preset::Fluidized; }

std::vector<Preset> all_presets() { return kAll; }

const std::vector<SceneKeySpec>& scene_schema() {
  static const std::vector<SceneKeySpec> schema = build_schema();
  return schema;
}

const SceneKeySpec* find_scene_key(const std::string& name) {
  for (const auto& s : scene_schema())
    if (s.name == name) return &s;
  return nullptr;
}

std::string scene_default_text(const std::string& key, Preset preset) {
  return format_value(default_value(key, preset), 15);
}

double Scene::real(const std::string& key) const { return std::get<double>(values.at(key)); }
int64_t Scene::integer(const std::string& key) const { return std::get<int64_t>(values.at(key)); }
bool Scene::flag(const std::string& key) const { return std::get<bool>(values.at(key)); }
const std::string& Scene::text(const std::string& key) const { return std::get<std::string>(values.at(key)); }
Vec3 Scene::vec(const std::string& key) const { return std::get<Vec3>(values.at(key)); }

bool Scene::wet() const {
  if (has("bridges") && !flag("bridges")) return false;
  return real("Bo") > 0.0 && real("Lambda") > 0.0;
}

std::vector<int> Scene::filter_cells() const {
  std::vector<int> out;
  if (!has("filter_cells")) return out;
  std::istringstream in(text("filter_cells"));
  std::string tok;
  while (in >> tok) {
    try {
      size_t pos = 0;
      const int k = std::stoi(tok, &pos);
      if (pos != tok.size()) throw std::invalid_argument(tok);
      out.push_back(k);
    } catch (const std::exception&) {
      throw SceneError("scene key 'filter_cells' = \"" + cut_for_message(text("filter_cells")) + "\": '" + cut_for_message(tok) +
                       "' is not an integer (give odd cell counts separated by spaces, e.g. \"3 5 7 9\")");
    }
  }
  return out;
}

double Scene::surface_tension() const {
  const double dp = real("dp");
  return real("Bo") * dp * dp * real("rho_p") * real("g") / 6.0;
}

Material Scene::material() const {
  Material m;
  m.dp = real("dp");
  m.rho_p = real("rho_p");
  m.kn = real("kn");
  m.gamma_n = real("gamma_n");
  m.kt = real("kt");
  m.gamma_t = real("gamma_t");
  m.mu_pp = real("mu_pp");
  return m;
}

DemSettings Scene::dem_settings() const {
  DemSettings s;
  s.box = {real("Lx"), real("Ly"), real("Lz")};
  s.material = material();
  s.gravity = has_gas(preset) || flag("gravity") ? Vec3{0.0, -real("g"), 0.0} : Vec3{};
  s.dt = real("dt_p");
  s.skin = real("neighbor_skin_over_dp") * s.material.dp;
  s.friction = flag("friction");
  s.liquid.wet = wet();
  if (s.liquid.wet) {
    s.liquid.surface_tension = surface_tension();
    s.liquid.Lambda = real("Lambda");
    s.liquid.theta = real("theta");
    s.liquid.law = text("bridge_law") == "mikami" ? BridgeLaw::Mikami : BridgeLaw::Willett;
    s.liquid.reading = text("mikami_coefficients") == "study" ? MikamiCoefficients::Study : MikamiCoefficients::Public;
    s.liquid.model = text("liquid_model") == "clbv" ? LiquidModel::ConstantVolume : LiquidModel::Transfer;
  }
  return s;
}

CfdDemSettings Scene::cfd_dem_settings() const {
  if (!has_gas(preset)) throw SceneError(std::string("preset ") + preset_name(preset) + " has no gas phase");
  CfdDemSettings c;
  c.dem = dem_settings();
  c.gravity = c.dem.gravity;
  GasSettings& g = c.gas;
  g.grid.n[0] = static_cast<int>(integer("Nx"));
  g.grid.n[1] = static_cast<int>(integer("Ny"));
  g.grid.n[2] = static_cast<int>(integer("Nz"));
  g.grid.h = real("Lx") / static_cast<double>(integer("Nx"));
  // The particle box is the grid's, so that both wrap at the same place.
  c.dem.box = g.grid.box();
  g.rho_g = real("rho_g");
  g.mu_g = real("mu_g");
  g.dt = real("dt_g");
  g.pressure_tol = real("pressure_tol");
  g.phi_max = real("phi_max");
  c.drag = drag_law();
  c.coupling = text("coupling") == "two-way" ? CouplingMode::TwoWay : CouplingMode::OneWay;
  const std::string& corr = text("drag_correction");
  c.drag_correction = corr == "none" ? 0.0 : corr == "dry-filtered" ? 1.0 : real("c_wet");
  return c;
}

DragLaw Scene::drag_law() const {
  // The schema allows only the laws' names (drag_law_names), so one is found.
  return *drag_law_from_name(text("drag_law"));
}

double Scene::terminal_velocity() const {
  const GasProperties gp{real("rho_g"), real("mu_g")};
  return with_drag_law(drag_law(), [&](auto law) {
    return wetbed::terminal_velocity<decltype(law)>(real("dp"), real("rho_p"), real("g"), gp);
  });
}

std::string Scene::to_toml() const {
  std::string out;
  for (const auto& [key, value] : values) out += key + " = " + format_value(value) + "\n";
  return out;
}

int64_t replicate_seed(int64_t point_seed, int64_t replicate) {
  if (replicate == 0) return point_seed;
  // splitmix64 (Steele, Lea & Flood 2014): a bijection of its input, so
  // replicates of one point get distinct seeds before the reduction.
  constexpr uint64_t kSeedLimit = 9'200'000'000'000'000'000ULL;  // the seed keys' range (above)
  uint64_t z = static_cast<uint64_t>(point_seed) + static_cast<uint64_t>(replicate) + 0x9e3779b97f4a7c15ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  z ^= z >> 31;
  return 1 + static_cast<int64_t>(z % (kSeedLimit - 1));
}

std::string scene_hash(const std::string& scene_toml) {
  return sha256_hex(scene_toml + "solver_version = \"" + solver_version() + "\"\n");
}

Scene parse_scene(const std::string& text, const std::string& source) {
  // Before toml++, which recurses per dotted part and nested value.
  if (const auto breach = find_toml_limit_breach(text)) throw SceneError(where(source, breach->line) + breach->what);
  toml::table tbl;
  try {
    tbl = toml::parse(text, source);
  } catch (const toml::parse_error& e) {
    const auto& b = e.source().begin;
    throw SceneError(source + ":" + std::to_string(b.line) + ":" + std::to_string(b.column) +
                     ": TOML syntax error: " + std::string(e.description()));
  }
  // The preset decides which keys apply.
  const toml::node* pnode = tbl.get("preset");
  if (!pnode) throw SceneError(where(source, 0) + "scene key 'preset' is missing: " + range_text(*find_scene_key("preset")));
  const auto ptext = pnode->value<std::string>();
  if (!ptext) throw SceneError(where(source, pnode->source().begin.line) + "scene key 'preset' must be a string");
  const Preset p = preset_from_text(*ptext, where(source, pnode->source().begin.line));

  std::map<std::string, SceneValue> given;
  for (const auto& [k, node] : tbl) {
    const std::string key(k.str());
    const std::string at = where(source, node.source().begin.line);
    const SceneKeySpec* spec = find_scene_key(key);
    if (!spec) throw SceneError(at + "unknown scene key '" + key + "' (preset " + preset_name(p) + " accepts: " +
                                applicable_keys(p) + ")");
    if (!applies(*spec, p))
      throw SceneError(at + "scene key '" + key + "' does not apply to preset " + preset_name(p) +
                       " (it accepts: " + applicable_keys(p) + ")");
    SceneValue raw;
    if (auto b = node.value_exact<bool>()) raw = *b;
    else if (auto i = node.value_exact<int64_t>()) raw = *i;
    else if (auto d = node.value_exact<double>()) raw = *d;
    else if (auto s = node.value_exact<std::string>()) raw = *s;
    else if (const toml::array* arr = node.as_array()) {
      if (arr->size() != 3) throw SceneError(at + "scene key '" + key + "' must be an array of three numbers");
      Vec3 v;
      for (int c = 0; c < 3; ++c) {
        auto x = (*arr)[static_cast<size_t>(c)].value<double>();
        if (!x) throw SceneError(at + "scene key '" + key + "' must be an array of three numbers");
        v[c] = *x;
      }
      raw = v;
    } else {
      throw SceneError(at + "scene key '" + key + "' has an unsupported TOML type (tables are not scene keys)");
    }
    given[key] = check_value(*spec, raw, at);
  }
  Scene sc;
  try {
    sc = finish(p, std::move(given));
  } catch (const SceneError& e) {
    throw SceneError(where(source, 0) + e.what());
  }
  // Outside the source prefix: the message is the one the runs gave when
  // they checked the step themselves.
  check_time_step(sc);
  return sc;
}

Scene load_scene_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw SceneError(path + ": cannot open scene file");
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_scene(ss.str(), path);
}

Scene make_scene(Preset p, const std::map<std::string, SceneValue>& values) {
  std::map<std::string, SceneValue> given;
  for (const auto& [key, raw] : values) {
    const SceneKeySpec* spec = find_scene_key(key);
    if (!spec) throw SceneError("unknown scene key '" + key + "'");
    if (key == "preset") continue;
    if (!applies(*spec, p)) throw SceneError("scene key '" + key + "' does not apply to preset " + preset_name(p));
    given[key] = check_value(*spec, raw, "");
  }
  Scene sc = finish(p, std::move(given));
  check_time_step(sc);
  return sc;
}

ResourceEstimate estimate_resources(const Scene& sc) {
  using namespace mem;
  const Counts c = count_items(sc);
  const double n = c.particles, cells = c.cells;
  const bool gas = has_gas(sc.preset);
  const bool lt = sc.wet() && sc.text("liquid_model") == "lt";
  const double dp = sc.real("dp");
  const double box[3] = {sc.real("Lx"), sc.real("Ly"), sc.real("Lz")};
  // Cells of the engine's rebuild grid (edge dp + skin) and of random insertion (edge dp).
  const double cutoff = dp * (1.0 + sc.real("neighbor_skin_over_dp"));
  double dem_cells = 1, insertion_cells = 1;
  for (double L : box) {
    dem_cells *= std::max(1.0, std::floor(L / cutoff));
    insertion_cells *= std::max(1.0, std::floor(L / dp));
  }
  const bool random_insertion = sc.has("phi") && sc.real("phi") <= 0.25 &&
                                (sc.preset == Preset::Fluidized || sc.preset == Preset::HomogeneousCooling);
  double per_particle = kParticle + kNeighbourEntriesPerParticle * (kEntry + (lt ? kEntryLt : 0.0)) +
                        kActiveEntriesPerParticle * (kActiveEntry + (lt ? kActiveEntryLt : 0.0)) +
                        (lt ? kParticleLt : 0.0) + kInitParticle + kFinalParticle;
  if (gas) per_particle += kParticleCoupled + kCouplingParticle;
  double bytes = kProcess + n * per_particle + dem_cells * kDemCell;
  if (random_insertion) bytes += insertion_cells * kInsertionCell + n * kInsertionParticle;
  if (gas) {
    const double modes = (std::floor(static_cast<double>(sc.integer("Nx")) / 2) + 1) *
                         static_cast<double>(sc.integer("Ny")) * static_cast<double>(sc.integer("Nz"));
    bytes += cells * (kGasCell + kFftReal + kFilterCell) + modes * kFftMode;
  }
  // What the run keeps until its end: the time series and the snapshots.
  const double t_end = sc.real("t_end");
  bytes += (std::floor(t_end / (sc.real("dt_p") * static_cast<double>(sc.integer("output_every")))) + 1) * kSample;
  if (gas && sc.real("snapshot_every") > 0.0)
    bytes += (std::floor(t_end / sc.real("snapshot_every")) + 1) * (n * kSnapshotParticle + cells * kSnapshotCell);
  ResourceEstimate e;
  e.particles = saturate(n);
  e.cells = saturate(cells);
  e.bytes = saturate(bytes);
  return e;
}

std::string format_bytes(int64_t bytes) {
  if (bytes < 1024) return std::to_string(bytes) + " bytes";
  const char* units[] = {"KiB", "MiB", "GiB", "TiB", "PiB", "EiB"};
  double v = static_cast<double>(bytes) / 1024.0;
  int u = 0;
  while (v >= 1024.0 && u < 5) {
    v /= 1024.0;
    ++u;
  }
  char buf[32];
  std::snprintf(buf, sizeof buf, v >= 100 ? "%.0f %s" : v >= 10 ? "%.1f %s" : "%.2f %s", v, units[u]);
  return buf;
}

std::optional<int64_t> parse_byte_size(const std::string& text) {
  size_t i = 0;
  while (i < text.size() && std::isdigit(static_cast<unsigned char>(text[i]))) ++i;
  if (i == 0 || i > 19) return std::nullopt;
  uint64_t v = 0;
  if (std::from_chars(text.data(), text.data() + i, v).ec != std::errc()) return std::nullopt;
  const std::string unit = text.substr(i);
  int shift = -1;
  const char* names[][3] = {{"", "", ""}, {"K", "KiB", "k"}, {"M", "MiB", "m"}, {"G", "GiB", "g"}, {"T", "TiB", "t"}};
  for (int k = 0; k < 5 && shift < 0; ++k)
    for (const char* n : names[k])
      if (unit == n && (k == 0 || *n)) shift = 10 * k;
  if (shift < 0) return std::nullopt;
  if (shift > 0 && v > (uint64_t{INT64_MAX} >> shift)) return std::nullopt;
  v <<= shift;
  if (v > uint64_t{INT64_MAX}) return std::nullopt;
  return static_cast<int64_t>(v);
}

namespace {
std::string with_commas(int64_t v) {
  std::string digits = std::to_string(v), out;
  for (size_t i = 0; i < digits.size(); ++i) {
    if (i > 0 && (digits.size() - i) % 3 == 0) out += ',';
    out += digits[i];
  }
  return out;
}
}  // namespace

std::string describe(const ResourceEstimate& e) {
  std::string out = with_commas(e.particles) + (e.particles == 1 ? " particle" : " particles");
  if (e.cells > 0) out += ", " + with_commas(e.cells) + " cells";
  return out + ", about " + format_bytes(e.bytes);
}

int64_t physical_memory_bytes() {
  const long pages = ::sysconf(_SC_PHYS_PAGES), page = ::sysconf(_SC_PAGE_SIZE);
  if (pages <= 0 || page <= 0) return 0;
  return static_cast<int64_t>(pages) * static_cast<int64_t>(page);
}

int64_t available_memory_bytes() {
  std::ifstream in("/proc/meminfo");
  std::string key, unit;
  int64_t value = 0;
  while (in >> key >> value) {
    std::getline(in, unit);
    if (key == "MemAvailable:") return value * 1024;
  }
  return 0;
}

}  // namespace wetbed
