#pragma once
// Thin RAII helpers over the HDF5 C API (the C++ API is not needed for the
// few calls we make, and the C API is stable across HDF5 versions).
#include <hdf5.h>

#include <cstdint>
#include <string>
#include <vector>

#include "wetbed/core/errors.hpp"
#include "wetbed/core/vec3.hpp"

namespace wetbed::h5 {

class Handle {
 public:
  Handle() = default;
  Handle(hid_t id, herr_t (*close)(hid_t)) : id_(id), close_(close) {
    if (id_ < 0) throw SolverError("HDF5 call failed");
  }
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  Handle(Handle&& o) noexcept : id_(o.id_), close_(o.close_) { o.id_ = -1; }
  ~Handle() {
    if (id_ >= 0 && close_) close_(id_);
  }
  hid_t get() const { return id_; }
  operator hid_t() const { return id_; }
  // Closes now and returns the close's status (negative: failed).
  herr_t close() {
    const herr_t rc = id_ >= 0 && close_ ? close_(id_) : 0;
    id_ = -1;
    return rc;
  }

 private:
  hid_t id_ = -1;
  herr_t (*close_)(hid_t) = nullptr;
};

inline Handle create_group(hid_t parent, const std::string& name) {
  return Handle(H5Gcreate2(parent, name.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Gclose);
}

inline void attr_string(hid_t obj, const std::string& name, const std::string& value) {
  Handle type(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(type, value.empty() ? 1 : value.size());
  H5Tset_cset(type, H5T_CSET_UTF8);
  Handle space(H5Screate(H5S_SCALAR), H5Sclose);
  Handle a(H5Acreate2(obj, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  const std::string v = value.empty() ? std::string(1, '\0') : value;
  if (H5Awrite(a, type, v.data()) < 0) throw SolverError("HDF5: writing attribute " + name + " failed");
}

inline void attr_double(hid_t obj, const std::string& name, double value) {
  Handle space(H5Screate(H5S_SCALAR), H5Sclose);
  Handle a(H5Acreate2(obj, name.c_str(), H5T_IEEE_F64LE, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  if (H5Awrite(a, H5T_NATIVE_DOUBLE, &value) < 0) throw SolverError("HDF5: writing attribute " + name + " failed");
}

inline void attr_int(hid_t obj, const std::string& name, int64_t value) {
  Handle space(H5Screate(H5S_SCALAR), H5Sclose);
  Handle a(H5Acreate2(obj, name.c_str(), H5T_STD_I64LE, space, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  if (H5Awrite(a, H5T_NATIVE_INT64, &value) < 0) throw SolverError("HDF5: writing attribute " + name + " failed");
}

inline void describe(hid_t obj, const std::string& units, const std::string& description) {
  attr_string(obj, "units", units);
  attr_string(obj, "description", description);
}

template <class T>
hid_t native_type();
template <>
inline hid_t native_type<unsigned char>() { return H5T_NATIVE_UCHAR; }
template <>
inline hid_t native_type<double>() { return H5T_NATIVE_DOUBLE; }
template <>
inline hid_t native_type<int64_t>() { return H5T_NATIVE_INT64; }
template <class T>
hid_t file_type();
template <>
inline hid_t file_type<unsigned char>() { return H5T_STD_U8LE; }
template <>
inline hid_t file_type<double>() { return H5T_IEEE_F64LE; }
template <>
inline hid_t file_type<int64_t>() { return H5T_STD_I64LE; }

template <class T>
void dataset(hid_t group, const std::string& name, const T* data, std::vector<hsize_t> dims, const std::string& units,
             const std::string& description) {
  Handle space(H5Screate_simple(static_cast<int>(dims.size()), dims.data(), nullptr), H5Sclose);
  Handle ds(H5Dcreate2(group, name.c_str(), file_type<T>(), space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT), H5Dclose);
  bool empty = false;
  for (hsize_t d : dims) empty |= d == 0;
  if (!empty && H5Dwrite(ds, native_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0)
    throw SolverError("HDF5: writing dataset " + name + " failed");
  describe(ds, units, description);
}

inline void dataset(hid_t g, const std::string& name, const std::vector<double>& v, const std::string& units,
                    const std::string& desc) {
  dataset<double>(g, name, v.data(), {v.size()}, units, desc);
}
inline void dataset(hid_t g, const std::string& name, const std::vector<int64_t>& v, const std::string& units,
                    const std::string& desc) {
  dataset<int64_t>(g, name, v.data(), {v.size()}, units, desc);
}
inline void dataset(hid_t g, const std::string& name, const std::vector<Vec3>& v, const std::string& units,
                    const std::string& desc) {
  static_assert(sizeof(Vec3) == 3 * sizeof(double));
  dataset<double>(g, name, reinterpret_cast<const double*>(v.data()), {v.size(), 3}, units, desc);
}

inline std::string read_attr_string(hid_t obj, const std::string& name) {
  Handle a(H5Aopen(obj, name.c_str(), H5P_DEFAULT), H5Aclose);
  Handle type(H5Aget_type(a), H5Tclose);
  const size_t size = H5Tget_size(type);
  std::string v(size, '\0');
  Handle mem(H5Tcopy(H5T_C_S1), H5Tclose);
  H5Tset_size(mem, size);
  H5Tset_cset(mem, H5Tget_cset(type));
  if (H5Aread(a, mem, v.data()) < 0) throw SolverError("HDF5: reading attribute " + name + " failed");
  while (!v.empty() && v.back() == '\0') v.pop_back();
  return v;
}

// Opens an existing file read-only; SolverError "PATH: KIND file not found"
// or "PATH: not an HDF5 file". HDF5's own error stack printing is off.
Handle open_readonly(const std::string& path, const std::string& kind);

// Writes a file through `fill(file)` under a temporary name, fsyncs it,
// renames it over `path` and fsyncs the folder: a reader sees the old file or
// the complete new one, never a partial one, even after a crash.
void write_atomically(const std::string& path, const std::string& format, void (*fill)(hid_t, const void*),
                      const void* context);

}  // namespace wetbed::h5
