# Small pieces that the client and the server both link, without the solver:
# random tokens (getrandom) and SHA-256 of buffers and files. The hash itself
# is wetbed_sha256 (OpenSSL EVP, solver/CMakeLists.txt), re-exported here.
add_library(wetbed_common STATIC random.cpp hash.cpp)
target_include_directories(wetbed_common PUBLIC include)
target_link_libraries(wetbed_common PUBLIC wetbed_sha256)

# Command lines (CLI11, header-only: libcli11-dev) with the rules every binary
# keeps (include/wetbed/cli.hpp).
add_library(wetbed_cli STATIC cli.cpp)
target_include_directories(wetbed_cli PUBLIC include)
target_link_libraries(wetbed_cli PUBLIC CLI11::CLI11)
