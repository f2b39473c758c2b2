# Small pieces that the solver, the client and the server link, each without
# the others. SHA-256 (OpenSSL EVP) on its own: the solver's scene_hash and
# checksums need it and nothing else from here.
add_library(wetbed_sha256 STATIC sha256.cpp)
target_include_directories(wetbed_sha256 PUBLIC include)
target_link_libraries(wetbed_sha256 PRIVATE OpenSSL::Crypto)

# Random tokens (getrandom) and SHA-256 of buffers and files, for the client
# and the server.
add_library(wetbed_common STATIC random.cpp hash.cpp)
target_include_directories(wetbed_common PUBLIC include)
target_link_libraries(wetbed_common PUBLIC wetbed_sha256)

# Command lines (CLI11, header-only: libcli11-dev) with the rules every binary
# keeps (include/wetbed/cli.hpp).
add_library(wetbed_cli STATIC cli.cpp)
target_include_directories(wetbed_cli PUBLIC include)
target_link_libraries(wetbed_cli PUBLIC CLI11::CLI11)
