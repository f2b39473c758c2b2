#include "wetbed/result_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>

#include "h5.hpp"

namespace wetbed {
namespace {

void fsync_path(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY);
  if (fd < 0) throw SolverError("cannot reopen " + path + " to fsync it");
  const int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0) throw SolverError("fsync of " + path + " failed");
}

void write_vec_if(hid_t g, const char* name, const std::vector<Vec3>& v, const char* units, const char* desc) {
  if (!v.empty()) h5::dataset(g, name, v, units, desc);
}
void write_if(hid_t g, const char* name, const std::vector<double>& v, const char* units, const char* desc) {
  if (!v.empty()) h5::dataset(g, name, v, units, desc);
}

void write_timeseries(hid_t file, const TimeSeries& ts) {
  h5::Handle g = h5::create_group(file, "timeseries");
  h5::describe(g, "", "time series sampled every output_every particle steps");
  h5::dataset(g, "time", ts.time, "s", "simulated time");
  h5::dataset(g, "kinetic_energy", ts.kinetic_energy, "J", "translational kinetic energy of all particles");
  h5::dataset(g, "rotational_energy", ts.rotational_energy, "J", "rotational kinetic energy of all particles");
  h5::dataset(g, "elastic_energy", ts.elastic_energy, "J", "energy stored in the contact springs");
  h5::dataset(g, "momentum", ts.momentum, "kg m/s", "total particle linear momentum (samples x 3)");
  h5::dataset(g, "contacts", ts.contacts, "1", "number of pairs in contact");
  h5::dataset(g, "bridges", ts.bridges, "1", "number of liquid bridges");
  h5::dataset(g, "liquid_total", ts.liquid_total, "m^3", "liquid on particles plus in bridges");
  h5::dataset(g, "max_overlap_over_dp", ts.max_overlap_over_dp, "1", "largest contact overlap over dp");
  write_vec_if(g, "slip", ts.slip, "m/s", "slip velocity: Favre-averaged gas velocity minus mean particle velocity (N x 3)");
  write_if(g, "slip_over_vt", ts.slip_over_vt, "1", "vertical (y) slip velocity over the terminal velocity v_t");
  write_vec_if(g, "gas_velocity_favre", ts.gas_velocity_favre, "m/s",
               "Favre (mass-weighted) mean gas velocity, sum eps u / sum eps (N x 3)");
  write_vec_if(g, "particle_velocity_mean", ts.particle_velocity_mean, "m/s", "mean particle velocity (N x 3)");
  write_if(g, "granular_temperature", ts.granular_temperature, "m^2/s^2",
           "granular temperature (1/3) <|v - <v>|^2> of the particles");
  if (!ts.pressure_iterations.empty())
    h5::dataset(g, "pressure_iterations", ts.pressure_iterations, "1",
                "conjugate-gradient iterations of the pressure equation at the sampled gas step");
  write_if(g, "pressure_residual", ts.pressure_residual, "1",
           "relative residual of the pressure equation at the sampled gas step");
  write_if(g, "continuity_residual", ts.continuity_residual, "1",
           "|div(eps u) + d(eps)/dt| over its value before the projection (2-norms), sampled gas step");
}

void write_final(hid_t file, const ParticleSnapshot& s) {
  h5::Handle g = h5::create_group(file, "final");
  h5::describe(g, "", "particle state at the end of the run, rows in particle id order");
  h5::dataset(g, "position", s.position, "m", "particle centre (N x 3)");
  h5::dataset(g, "velocity", s.velocity, "m/s", "particle velocity (N x 3)");
  h5::dataset(g, "angular_velocity", s.angular_velocity, "rad/s", "particle angular velocity (N x 3)");
  if (!s.free_liquid.empty()) h5::dataset(g, "free_liquid", s.free_liquid, "m^3", "free liquid on each particle (LT)");
}

void write_summary(hid_t file, const Summary& summary) {
  h5::Handle g = h5::create_group(file, "summary");
  h5::describe(g, "", "scalar results of the run; each attribute X has X_units and X_description beside it");
  for (const auto& it : summary.items) {
    if (const auto* d = std::get_if<double>(&it.value)) h5::attr_double(g, it.name, *d);
    else if (const auto* i = std::get_if<int64_t>(&it.value)) h5::attr_int(g, it.name, *i);
    else h5::attr_string(g, it.name, std::get<std::string>(it.value));
    h5::attr_string(g, it.name + "_units", it.units);
    h5::attr_string(g, it.name + "_description", it.description);
  }
}

}  // namespace

void h5::write_atomically(const std::string& path, const std::string& format, void (*fill)(hid_t, const void*),
                          const void* context) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // errors are reported as exceptions, not HDF5 stack dumps
  const hid_t created = H5Fcreate(tmp.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  if (created < 0) throw SolverError("cannot create " + tmp + " (does the folder exist and is it writable?)");
  try {
    h5::Handle file(created, H5Fclose);
    h5::attr_string(file, "format", format);
    h5::attr_string(file, "solver_version", solver_version());
    fill(file, context);
    H5Fflush(file, H5F_SCOPE_GLOBAL);
  } catch (...) {
    std::remove(tmp.c_str());
    throw;
  }
  fsync_path(tmp);
  std::error_code ec;
  std::filesystem::rename(tmp, path, ec);
  if (ec) throw SolverError("cannot rename " + tmp + " to " + path + ": " + ec.message());
  const std::string dir = std::filesystem::path(path).parent_path().string();
  fsync_path(dir.empty() ? "." : dir);
}

namespace {

void fill_result(hid_t file, const void* context) {
  const RunResult& r = *static_cast<const RunResult*>(context);
  h5::attr_string(file, "preset", preset_name(r.scene.preset));
  write_timeseries(file, r.timeseries);
  write_final(file, r.final_state);
  write_summary(file, r.summary);
}

}  // namespace

void write_result_file(const std::string& path, const RunResult& r) {
  h5::write_atomically(path, "wetbed-result", fill_result, &r);
}

}  // namespace wetbed
