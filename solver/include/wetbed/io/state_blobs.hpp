#pragma once
// Named byte images of a solver's internal arrays, for checkpoints. A restart
// copies the bytes back, so a resumed run continues bitwise as if it had never
// stopped (same build, same thread count).
#include <cstring>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "wetbed/core/errors.hpp"

namespace wetbed {

struct StateBlobs {
  std::vector<std::pair<std::string, std::vector<unsigned char>>> items;

  template <class T>
  void put(const std::string& name, const std::vector<T>& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    std::vector<unsigned char> bytes(v.size() * sizeof(T));
    if (!bytes.empty()) std::memcpy(bytes.data(), v.data(), bytes.size());
    items.emplace_back(name, std::move(bytes));
  }
  template <class T>
  void put_value(const std::string& name, const T& x) {
    put(name, std::vector<T>{x});
  }

  // Replaces item `name` by the single value x (appends it when missing):
  // how a branch rewrites a checkpoint's step counts before loading them.
  template <class T>
  void set_value(const std::string& name, const T& x) {
    static_assert(std::is_trivially_copyable_v<T>);
    std::vector<unsigned char> bytes(sizeof(T));
    std::memcpy(bytes.data(), &x, sizeof(T));
    for (auto& item : items)
      if (item.first == name) {
        item.second = std::move(bytes);
        return;
      }
    items.emplace_back(name, std::move(bytes));
  }

  // Replaces item `name` by the items v (appends it when missing).
  template <class T>
  void set(const std::string& name, const std::vector<T>& v) {
    static_assert(std::is_trivially_copyable_v<T>);
    for (auto& item : items)
      if (item.first == name) {
        item.second.resize(v.size() * sizeof(T));
        if (!v.empty()) std::memcpy(item.second.data(), v.data(), item.second.size());
        return;
      }
    put(name, v);
  }

  bool has(const std::string& name) const {
    for (const auto& item : items)
      if (item.first == name) return true;
    return false;
  }
  const std::vector<unsigned char>& bytes(const std::string& name) const {
    for (const auto& [n, b] : items)
      if (n == name) return b;
    throw SolverError("checkpoint has no item '" + name + "'");
  }
  template <class T>
  void get(const std::string& name, std::vector<T>& v) const {
    static_assert(std::is_trivially_copyable_v<T>);
    const auto& b = bytes(name);
    if (b.size() % sizeof(T) != 0) throw SolverError("checkpoint item '" + name + "' has a wrong size");
    v.resize(b.size() / sizeof(T));
    if (!b.empty()) std::memcpy(v.data(), b.data(), b.size());
  }
  template <class T>
  T get_value(const std::string& name) const {
    std::vector<T> v;
    get(name, v);
    if (v.size() != 1) throw SolverError("checkpoint item '" + name + "' is not a single value");
    return v[0];
  }
};

// A checkpoint lists its items once, in a `visit(archive)` function; these
// two archives write the items into blobs or read them back, so saving and
// loading cannot drift apart.
struct SaveArchive {
  StateBlobs& blobs;
  template <class T>
  void items(const std::string& name, const std::vector<T>& v) { blobs.put(name, v); }
  // Items that checkpoints of older builds lack (LoadArchive leaves them empty).
  template <class T>
  void optional_items(const std::string& name, const std::vector<T>& v) { blobs.put(name, v); }
  template <class T>
  void value(const std::string& name, const T& x) { blobs.put_value(name, x); }
};
struct LoadArchive {
  const StateBlobs& blobs;
  template <class T>
  void items(const std::string& name, std::vector<T>& v) { blobs.get(name, v); }
  template <class T>
  void optional_items(const std::string& name, std::vector<T>& v) {
    if (blobs.has(name)) blobs.get(name, v);
    else v.clear();
  }
  template <class T>
  void value(const std::string& name, T& x) { x = blobs.get_value<T>(name); }
};

}  // namespace wetbed
