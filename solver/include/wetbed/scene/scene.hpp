#pragma once
// Scenes: one simulation's parameter set, read from TOML.
//
// Every key is described once in a schema (name, type, default, allowed
// range, units, the presets it applies to). Parsing, validation, the
// defaults-filled canonical text (`scene_toml`) and `wetbed-worker keys` all
// come from that one table, so they cannot drift apart.
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "wetbed/coupling/cfd_dem.hpp"
#include "wetbed/coupling/drag.hpp"
#include "wetbed/dem/dem_engine.hpp"
#include "wetbed/core/vec3.hpp"

namespace wetbed {

enum class Preset { BinaryCollision, HomogeneousCooling, Sedimentation, Fluidized };

// Presets with a gas phase (CFD-DEM); the others are DEM only and allocate no grid.
bool has_gas(Preset p);
// Presets whose runs write checkpoints and restart from them (all but
// binary-collision, which lasts a fraction of a second).
bool has_checkpoints(Preset p);

const char* preset_name(Preset p);
std::vector<Preset> all_presets();

using SceneValue = std::variant<bool, int64_t, double, std::string, Vec3>;

enum class ValueKind { Bool, Int, Real, Text, Vector };

struct SceneKeySpec {
  std::string name;
  ValueKind kind;
  std::string units;        // SI units, "" for dimensionless / "1"
  std::string description;
  double min = 0.0, max = 0.0;  // inclusive bounds for Int / Real / each Vector component
  bool min_open = false;        // true: value must be > min
  std::vector<std::string> choices;  // allowed Text values
  std::vector<Preset> presets;       // presets the key applies to
};

// The whole schema, in documentation order.
const std::vector<SceneKeySpec>& scene_schema();
const SceneKeySpec* find_scene_key(const std::string& name);
// The default of a key for a preset, as TOML text.
std::string scene_default_text(const std::string& key, Preset preset);

struct Scene {
  Preset preset = Preset::HomogeneousCooling;
  // Resolved values of every key that applies to the preset (defaults filled).
  std::map<std::string, SceneValue> values;

  double real(const std::string& key) const;
  int64_t integer(const std::string& key) const;
  bool flag(const std::string& key) const;
  const std::string& text(const std::string& key) const;
  Vec3 vec(const std::string& key) const;
  bool has(const std::string& key) const { return values.count(key) != 0; }

  // Derived quantities.
  bool wet() const;
  double surface_tension() const;  // gamma = Bo dp^2 rho_p g / 6, N/m
  Material material() const;
  DemSettings dem_settings() const;
  // Gas presets only: grid, gas, drag and coupling settings.
  CfdDemSettings cfd_dem_settings() const;
  DragLaw drag_law() const;           // gas presets: `drag_law`
  double terminal_velocity() const;   // gas presets: single-particle v_t of the scene's drag law, m/s
  std::vector<int> filter_cells() const;  // parsed `filter_cells` (gas presets; empty: no filtering)

  // Canonical TOML of the scene as run: every applicable key, sorted, numbers
  // printed with 17 significant digits.
  std::string to_toml() const;
};

// Parses a scene from TOML text. `source` names the file in messages.
// Throws SceneError naming line, key, value and the allowed range.
//
// Every way of making a scene (these three) also checks the particle time
// step against the collision time: dt_p > t_c / 10 is refused (SceneError
// with the computed limit, not prefixed by the source) unless allow_large_dt
// is set. So a scene in hand can be run; no caller has to remember the check.
Scene parse_scene(const std::string& toml_text, const std::string& source = "scene");
Scene load_scene_file(const std::string& path);

// Builds a scene from explicit values (for tests and the bench); the same
// validation as the TOML path.
Scene make_scene(Preset preset, const std::map<std::string, SceneValue>& values);

// What a run of a scene needs, estimated from the scene alone (no
// allocation): the particle and fluid-cell counts and the peak memory in
// bytes. The byte counts per particle, per neighbour-list entry, per fluid
// cell, per time-series sample and per snapshot are those of the solver's
// data structures (listed where they are defined, scene.cpp); the neighbour
// list is counted at kNeighbourEntriesPerParticle entries per particle.
// Counts and bytes saturate at INT64_MAX. The server refuses a job above its
// --max-job-memory and a worker leases none above its --max-memory.
struct ResourceEstimate {
  int64_t particles = 0;
  int64_t cells = 0;  // fluid cells; 0 for the DEM-only presets
  int64_t bytes = 0;  // peak memory of the run (resident), bytes
};
// The neighbour list's bound: pairs within dp + skin (1.25 dp by default) of
// a particle average 8 phi (1 + skin/dp)^3, 9.4 at phi 0.6; 16 is also the
// list's first scratch stride (dem_system.hpp), doubled only on overflow.
inline constexpr int64_t kNeighbourEntriesPerParticle = 16;
// The solver indexes particles and fluid cells with 32-bit integers; the
// scene checks refuse more (naming the keys, the count and this limit).
inline constexpr int64_t kMaxParticles = 2147483647, kMaxCells = 2147483647;
ResourceEstimate estimate_resources(const Scene& scene);
// "1.5 GiB" (binary units, three significant digits), "512 bytes".
std::string format_bytes(int64_t bytes);
// A size as given on a command line: a whole number of bytes, optionally with
// a binary suffix K, M, G, T (or KiB, MiB, GiB, TiB): "512M", "32GiB".
// nullopt for anything else or above INT64_MAX.
std::optional<int64_t> parse_byte_size(const std::string& text);
// "64,013 particles, 23,328 cells, about 412 MiB" (cells left out when 0).
std::string describe(const ResourceEstimate& e);
// This machine's physical memory (sysconf), bytes; 0 when unknown.
int64_t physical_memory_bytes();
// Memory available to new allocations now (MemAvailable of /proc/meminfo), bytes; 0 when unknown.
int64_t available_memory_bytes();

// The summary's scene_hash (and the service's job hash): SHA-256 of the
// canonical scene text plus the solver version line, so equal hashes mean
// the same physics run by the same code.
std::string scene_hash(const std::string& scene_toml);

// Replicate r's seed from the point's seed: r = 0 keeps it; otherwise
// 1 + splitmix64(seed + r) mod (9.2e18 - 1), so within the scene key's range.
// A sweep's replicates (server/sweep.cpp) derive `seed` with it, and with
// start_from `branch_seed` (never 0 for r > 0); the speed-against-error
// ladder's local runs take the same branch_seeds as its sweeps.
int64_t replicate_seed(int64_t point_seed, int64_t replicate);

}  // namespace wetbed
