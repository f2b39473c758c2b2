// SHA-256 through OpenSSL's EVP digest interface (libcrypto).
#include "wetbed/sha256.hpp"

#include <openssl/evp.h>

#include <stdexcept>

namespace wetbed {

namespace {

[[noreturn]] void fail(const char* what) { throw std::runtime_error(std::string("SHA-256: ") + what + " failed"); }

std::string to_hex(const unsigned char* digest, unsigned int size) {
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string out(2 * size, '0');
  for (unsigned int i = 0; i < size; ++i) {
    out[2 * i] = kDigits[digest[i] >> 4];
    out[2 * i + 1] = kDigits[digest[i] & 15];
  }
  return out;
}

}  // namespace

void Sha256Stream::FreeContext::operator()(evp_md_ctx_st* c) const { EVP_MD_CTX_free(c); }

Sha256Stream::Sha256Stream() : ctx_(EVP_MD_CTX_new()) {
  if (!ctx_) fail("EVP_MD_CTX_new");
  reset();
}

Sha256Stream::~Sha256Stream() = default;

void Sha256Stream::reset() {
  if (EVP_DigestInit_ex(ctx_.get(), EVP_sha256(), nullptr) != 1) fail("EVP_DigestInit_ex");
  total_ = 0;
}

void Sha256Stream::update(const void* data, size_t size) {
  if (size == 0) return;
  if (EVP_DigestUpdate(ctx_.get(), data, size) != 1) fail("EVP_DigestUpdate");
  total_ += size;
}

std::string Sha256Stream::hex_digest() {
  unsigned char digest[EVP_MAX_MD_SIZE];
  unsigned int size = 0;
  if (EVP_DigestFinal_ex(ctx_.get(), digest, &size) != 1) fail("EVP_DigestFinal_ex");
  return to_hex(digest, size);
}

std::string sha256_hex(const void* data, size_t size) {
  Sha256Stream h;
  h.update(data, size);
  return h.hex_digest();
}

}  // namespace wetbed
