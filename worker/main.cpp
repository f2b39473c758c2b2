// wetbed-worker: runs scenes. `run` executes one scene locally and writes its
// HDF5 result; later, `serve` leases jobs from a wetbed-server.
#include <unistd.h>

#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <string>
#include <vector>

#include "wetbed/core/errors.hpp"
#include "wetbed/io/result_file.hpp"
#include "wetbed/run/run.hpp"
#include "wetbed/scene/scene.hpp"
#include "serve.hpp"
#include "wetbed/cli.hpp"

namespace {

// Exit codes (documented in --help and README).
constexpr int kExitOk = 0;
constexpr int kExitUsage = 2;
constexpr int kExitScene = 3;
constexpr int kExitSolver = 4;
constexpr int kExitIo = 5;
constexpr int kExitInterrupted = 6;

// Set from signal handlers, polled by the run loop between gas steps.
volatile std::sig_atomic_t g_checkpoint_requested = 0;
volatile std::sig_atomic_t g_stop_requested = 0;
extern "C" void on_usr1(int) { g_checkpoint_requested = 1; }
extern "C" void on_stop(int) { g_stop_requested = 1; }

const char* kUsage = R"(wetbed-worker: run wetbed scenes

Usage:
  wetbed-worker run SCENE.toml --out RESULT.h5 [--threads N] [--quiet]
                [--checkpoint FILE] [--checkpoint-every SECONDS] [--restart FILE
                [--restart-any-build]]
  wetbed-worker serve [--server ADDR] [--token-file FILE] [--threads N] ...
  wetbed-worker keys [PRESET]
  wetbed-worker --help | --version

Presets: binary-collision, homogeneous-cooling (DEM only, no grid),
sedimentation (one particle in gas), fluidized (the periodic wet or dry
fluidized bed, CFD-DEM). `wetbed-worker keys PRESET` lists the keys of one.

run     Runs one scene locally (no server) and writes the HDF5 result file:
        /timeseries (time, kinetic_energy, rotational_energy, elastic_energy,
        momentum, contacts, bridges, Z, liquid_total, max_overlap_over_dp; gas
        presets add slip, slip_over_vt, gas_velocity_favre,
        particle_velocity_mean, granular_temperature, pressure_iterations,
        pressure_residual, continuity_residual, phi_clamped_cells), /final (position, velocity,
        angular_velocity in particle id order) and /summary attributes (for
        binary collisions: restitution, contact_time_s, captured; for gas
        presets: v_t, slip_over_vt_final, timings). Every item has units and
        description. Progress goes to stderr. The file is written atomically.
        --threads N   OpenMP threads (default: all cores). Results are
                      identical for any N (tested for 1 and 2).
        --quiet       no progress output
        Every preset but binary-collision can checkpoint (the whole state,
        written atomically):
        --checkpoint FILE         where checkpoints go (default RESULT.h5.checkpoint)
        --checkpoint-every S      write one every S seconds of wall time
        --restart FILE            continue from a checkpoint; the scene must be
                                  the same except t_end, and the checkpoint of
                                  the same build (solver_build: version, commit,
                                  compiler and flags, CPU vector level). The
                                  result equals an uninterrupted run's bit for
                                  bit, for any thread count. A scene that also
                                  changes numerical keys (dt_p, dt_g, the grid
                                  Nx Ny Nz for the same box, drag_correction,
                                  pressure_tol, ...) or sampling keys branches
                                  the run: the result records the checkpoint
                                  (summary branched_from, branched_keys); a
                                  changed physical key is refused (exit 3).
                                  docs/model.md, "Branching a run".
        --restart-any-build       also take a checkpoint of another build of the
                                  same version (the result is then not bitwise
                                  equal to an uninterrupted run of either).
        Signals: SIGUSR1 writes a checkpoint at the next gas step (DEM-only
        scenes: the next output sample); SIGINT or SIGTERM write one and stop
        (exit code 6).
serve   Leases jobs from a wetbed-server, runs them, heartbeats progress and
        uploads the results (`wetbed-worker serve --help`).
keys    Lists every scene key with its units, default range and meaning,
        for all presets or one.

Exit codes: 0 ok, 2 usage error, 3 scene error (bad key or value; the
message names the key, the value and the allowed range), 4 solver error
(NaN/Inf: the message names the step, particle or cell and quantity), 5 I/O
error, 6 interrupted (checkpoint written; resume with --restart).
)";

int usage_error(const std::string& msg) {
  std::cerr << "wetbed-worker: " << msg << "\n\n" << kUsage;
  return kExitUsage;
}

void print_progress(const wetbed::Progress& p, bool tty) {
  const double frac = p.t_end > 0 ? std::min(1.0, p.time / p.t_end) : 1.0;
  const double rate = p.wall_seconds > 0 ? static_cast<double>(p.steps) * p.particles / p.wall_seconds : 0.0;
  const double eta = frac > 0 ? p.wall_seconds * (1.0 - frac) / frac : 0.0;
  const int width = 30;
  const int filled = static_cast<int>(frac * width);
  std::string bar(static_cast<size_t>(filled), '#');
  bar += std::string(static_cast<size_t>(width - filled), '.');
  std::fprintf(stderr, "%s[%s] %5.1f%%  t = %.4g / %.4g s  %.3g particle-steps/s  ETA %.0f s%s",
               tty ? "\r" : "", bar.c_str(), 100.0 * frac, p.time, p.t_end, rate, eta, tty ? "" : "\n");
  std::fflush(stderr);
}

int cmd_run(const std::vector<std::string>& args) {
  std::string scene_path, out_path, checkpoint_path, restart_path;
  int threads = 0;
  bool quiet = false, restart_any_build = false;
  double checkpoint_every = 0.0;
  int64_t stop_after = -1, stop_after_steps = -1;
  CLI::App app("wetbed-worker run", "wetbed-worker run");
  wetbed::cli::setup(app);
  std::string threads_text, every_text, stop_after_text, stop_after_steps_text;
  app.add_option("SCENE", scene_path);
  app.add_option("--out", out_path);
  app.add_option("--checkpoint", checkpoint_path);
  app.add_option("--restart", restart_path);
  app.add_flag("--restart-any-build");
  app.add_option("--checkpoint-every", every_text);
  // Testing aids: behave as if SIGTERM arrived after N gas steps (or, for
  // DEM-only scenes, N particle steps).
  app.add_option("--stop-after-gas-steps", stop_after_text);
  app.add_option("--stop-after-steps", stop_after_steps_text);
  app.add_option("--threads", threads_text);
  app.add_flag("--quiet");
  try {
    wetbed::cli::parse(app, args);
  } catch (const CLI::CallForHelp&) {
    std::cout << kUsage;
    return kExitOk;
  } catch (const wetbed::cli::UsageError& e) {
    return usage_error(e.what());
  }
  restart_any_build = app.count("--restart-any-build") > 0;
  quiet = app.count("--quiet") > 0;
  if (app.count("--checkpoint-every")) {
    try {
      checkpoint_every = std::stod(every_text);
    } catch (...) {
      checkpoint_every = -1.0;
    }
    if (!(checkpoint_every > 0.0))
      return usage_error("--checkpoint-every must be a positive number of seconds, got '" + every_text + "'");
  }
  if (app.count("--stop-after-gas-steps")) stop_after = std::stoll(stop_after_text);
  if (app.count("--stop-after-steps")) stop_after_steps = std::stoll(stop_after_steps_text);
  if (app.count("--threads")) {
    try {
      threads = std::stoi(threads_text);
    } catch (...) {
      threads = -1;
    }
    if (threads < 1) return usage_error("--threads must be a positive integer, got '" + threads_text + "'");
  }
  if (scene_path.empty()) return usage_error("run needs a scene file");
  if (out_path.empty()) return usage_error("run needs --out RESULT.h5");

  {
    // Refuse an unwritable destination before spending the run on it.
    std::string dir = std::filesystem::path(out_path).parent_path().string();
    if (dir.empty()) dir = ".";
    if (access(dir.c_str(), W_OK) != 0) {
      std::cerr << "wetbed-worker: cannot write " << out_path << ": folder " << dir
                << " does not exist or is not writable\n";
      return kExitIo;
    }
  }
  wetbed::Scene scene;
  try {
    scene = wetbed::load_scene_file(scene_path);
  } catch (const wetbed::SceneError& e) {
    std::cerr << "wetbed-worker: scene error: " << e.what() << "\n";
    return kExitScene;
  }
  if (!quiet) std::cerr << "wetbed-worker: " << scene_path << ": " << wetbed::describe(wetbed::estimate_resources(scene))
                        << " (estimate)\n";
  const bool tty = isatty(STDERR_FILENO);
  wetbed::RunOptions opt;
  opt.threads = threads;
  opt.progress_interval_s = tty ? 0.5 : 5.0;
  if (!quiet) opt.progress = [tty](const wetbed::Progress& p) { print_progress(p, tty); };
  if (wetbed::has_checkpoints(scene.preset)) {
    opt.checkpoint_path = checkpoint_path.empty() ? out_path + ".checkpoint" : checkpoint_path;
    opt.checkpoint_interval_s = checkpoint_every;
    opt.restart_path = restart_path;
    opt.restart_any_build = restart_any_build;
    opt.stop_after_gas_steps = stop_after;
    opt.stop_after_steps = stop_after_steps;
    opt.checkpoint_requested = [] {
      const bool r = g_checkpoint_requested != 0;
      g_checkpoint_requested = 0;
      return r;
    };
    opt.stop_requested = [] { return g_stop_requested != 0; };
    std::signal(SIGUSR1, on_usr1);
    std::signal(SIGINT, on_stop);
    std::signal(SIGTERM, on_stop);
  } else if (!checkpoint_path.empty() || !restart_path.empty() || checkpoint_every > 0.0) {
    std::cerr << "wetbed-worker: checkpoints are available for every preset but binary-collision (which lasts a "
                 "fraction of a second), not for "
              << wetbed::preset_name(scene.preset) << "\n";
    return kExitUsage;
  }
  wetbed::RunResult result;
  try {
    result = wetbed::run_scene(scene, opt);
  } catch (const wetbed::SceneError& e) {
    std::cerr << "\nwetbed-worker: scene error: " << e.what() << "\n";
    return kExitScene;
  } catch (const wetbed::SolverError& e) {
    std::cerr << "\nwetbed-worker: solver error: " << e.what() << "\n";
    return kExitSolver;
  } catch (const std::exception& e) {
    std::cerr << "\nwetbed-worker: error: " << e.what() << "\n";
    return kExitIo;
  }
  if (!quiet && tty) std::fprintf(stderr, "\n");
  if (result.interrupted) {
    std::cerr << "wetbed-worker: interrupted at t = " << result.summary.number("t_end_s") << " s; checkpoint written to "
              << opt.checkpoint_path << " (continue with --restart " << opt.checkpoint_path << ")\n";
    return kExitInterrupted;
  }
  try {
    wetbed::write_result_file(out_path, result);
  } catch (const std::exception& e) {
    std::cerr << "wetbed-worker: cannot write " << out_path << ": " << e.what() << "\n";
    return kExitIo;
  }
  if (!quiet) {
    std::cerr << "wrote " << out_path << "\n";
    for (const auto& it : result.summary.items) {
      if (it.name == "scene_toml") continue;
      std::cerr << "  " << it.name << " = ";
      std::visit([](const auto& v) { std::cerr << v; }, it.value);
      std::cerr << (it.units.empty() || it.units == "1" ? "" : " " + it.units) << "\n";
    }
  }
  return kExitOk;
}

int cmd_keys(const std::vector<std::string>& args) {
  for (const auto& spec : wetbed::scene_schema()) {
    bool show = args.empty();
    wetbed::Preset shown = spec.presets.front();  // whose default to print
    std::string presets;
    for (auto p : spec.presets) {
      presets += (presets.empty() ? "" : ",") + std::string(wetbed::preset_name(p));
      if (!args.empty() && args[0] == wetbed::preset_name(p)) {
        show = true;
        shown = p;
      }
    }
    if (!show) continue;
    std::cout << spec.name << " [" << (spec.units.empty() ? "-" : spec.units) << "]  " << spec.description;
    if (!spec.choices.empty()) {
      std::cout << " (";
      for (size_t i = 0; i < spec.choices.size(); ++i) std::cout << (i ? "|" : "") << spec.choices[i];
      std::cout << ")";
    } else if (spec.kind != wetbed::ValueKind::Bool && spec.kind != wetbed::ValueKind::Text) {
      std::cout << " (" << spec.min << (spec.min_open ? " < x <= " : " <= x <= ") << spec.max << ")";
    }
    std::cout << "  default " << wetbed::scene_default_text(spec.name, shown) << "  presets: " << presets << "\n";
  }
  return kExitOk;
}

}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty()) return usage_error("no command given");
  const std::string cmd = args[0];
  args.erase(args.begin());
  if (cmd == "--help" || cmd == "-h" || cmd == "help") {
    std::cout << kUsage;
    return kExitOk;
  }
  if (cmd == "--version") {
    std::cout << "wetbed-worker " << wetbed::solver_version() << " (build " << wetbed::solver_build() << ")\n";
    return kExitOk;
  }
  if (cmd == "run") return cmd_run(args);
  if (cmd == "serve") return wetbed::worker::cmd_serve(args);
  if (cmd == "keys") return cmd_keys(args);
  return usage_error("unknown command '" + cmd + "'");
}
