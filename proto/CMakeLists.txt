# The gRPC API (wetbed.v1): C++ messages and stubs generated from
# wetbed/v1/wetbed.proto into the build tree, as the static library
# wetbed_proto. Consumers include "wetbed/v1/wetbed.grpc.pb.h" (stubs and
# services) or "wetbed/v1/wetbed.pb.h" (messages only).
#
# Dependencies are Debian 12's packages: libgrpc++-dev, libprotobuf-dev,
# protobuf-compiler, protobuf-compiler-grpc. Their gRPC CMake config
# (/usr/lib/x86_64-linux-gnu/cmake/grpc) is complete and also finds Protobuf
# through CMake's FindProtobuf; without it, pkg-config (grpc++, protobuf) and
# plain find_program / find_library are used.

find_package(gRPC CONFIG QUIET)
if(TARGET gRPC::grpc++ AND TARGET gRPC::grpc_cpp_plugin AND TARGET protobuf::libprotobuf)
  set(WETBED_PROTOC $<TARGET_FILE:protobuf::protoc>)
  set(WETBED_GRPC_CPP_PLUGIN $<TARGET_FILE:gRPC::grpc_cpp_plugin>)
  set(WETBED_PROTO_LIBS protobuf::libprotobuf gRPC::grpc++)
  set(WETBED_PROTOBUF_IMPORT_DIR ${Protobuf_INCLUDE_DIRS})
  if(TARGET gRPC::grpc++_reflection)
    set(WETBED_GRPC_REFLECTION gRPC::grpc++_reflection)
  endif()
  message(STATUS "wetbed proto: gRPC ${gRPC_VERSION} and Protobuf ${Protobuf_VERSION} (CMake config)")
else()
  pkg_check_modules(GRPCPP REQUIRED IMPORTED_TARGET grpc++)
  pkg_check_modules(PROTOBUF REQUIRED IMPORTED_TARGET protobuf)
  find_program(WETBED_PROTOC protoc REQUIRED)
  find_program(WETBED_GRPC_CPP_PLUGIN grpc_cpp_plugin REQUIRED)
  set(WETBED_PROTO_LIBS PkgConfig::PROTOBUF PkgConfig::GRPCPP)
  set(WETBED_PROTOBUF_IMPORT_DIR ${PROTOBUF_INCLUDEDIR})
  find_library(WETBED_GRPC_REFLECTION_LIB grpc++_reflection)
  if(WETBED_GRPC_REFLECTION_LIB)
    set(WETBED_GRPC_REFLECTION ${WETBED_GRPC_REFLECTION_LIB})
  endif()
  message(STATUS "wetbed proto: gRPC ${GRPCPP_VERSION} and Protobuf ${PROTOBUF_VERSION} (pkg-config)")
endif()

set(WETBED_PROTO_GEN_DIR ${CMAKE_CURRENT_BINARY_DIR}/gen)
# wetbed_proto: the API. grpc/health/v1/health.proto (a copy of the standard
# health protocol) goes into its own library, wetbed_health_proto, for clients
# and tests only: the server's health service is libgrpc++'s own.
set(WETBED_PROTO_FILES wetbed/v1/wetbed.proto)
set(WETBED_HEALTH_PROTO_FILES grpc/health/v1/health.proto)
set(WETBED_PROTO_SOURCES)
set(WETBED_HEALTH_PROTO_SOURCES)
foreach(proto ${WETBED_PROTO_FILES} ${WETBED_HEALTH_PROTO_FILES})
  string(REGEX REPLACE "\\.proto$" "" base ${proto})
  set(outputs
      ${WETBED_PROTO_GEN_DIR}/${base}.pb.cc ${WETBED_PROTO_GEN_DIR}/${base}.pb.h
      ${WETBED_PROTO_GEN_DIR}/${base}.grpc.pb.cc ${WETBED_PROTO_GEN_DIR}/${base}.grpc.pb.h)
  add_custom_command(
    OUTPUT ${outputs}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${WETBED_PROTO_GEN_DIR}
    COMMAND ${WETBED_PROTOC}
            --proto_path=${CMAKE_CURRENT_SOURCE_DIR}
            --proto_path=${WETBED_PROTOBUF_IMPORT_DIR}
            --cpp_out=${WETBED_PROTO_GEN_DIR}
            --grpc_out=${WETBED_PROTO_GEN_DIR}
            --plugin=protoc-gen-grpc=${WETBED_GRPC_CPP_PLUGIN}
            ${proto}
    WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${proto}
    COMMENT "Generating C++ code from proto/${proto}"
    VERBATIM)
  if(proto IN_LIST WETBED_HEALTH_PROTO_FILES)
    list(APPEND WETBED_HEALTH_PROTO_SOURCES ${outputs})
  else()
    list(APPEND WETBED_PROTO_SOURCES ${outputs})
  endif()
endforeach()

add_library(wetbed_proto STATIC ${WETBED_PROTO_SOURCES})
# Generated code is not ours to fix. GCC 12 with Protobuf 3.21 / gRPC 1.51
# reports nothing for it under -Wall -Wextra, so its sources keep the project's
# warnings; SYSTEM keeps any warning a newer protoc's headers might bring out
# of the code that includes them.
target_include_directories(wetbed_proto SYSTEM PUBLIC ${WETBED_PROTO_GEN_DIR})
target_link_libraries(wetbed_proto PUBLIC ${WETBED_PROTO_LIBS})

# Stubs for grpc.health.v1.Health (include "grpc/health/v1/health.grpc.pb.h").
add_library(wetbed_health_proto STATIC ${WETBED_HEALTH_PROTO_SOURCES})
target_include_directories(wetbed_health_proto SYSTEM PUBLIC ${WETBED_PROTO_GEN_DIR})
target_link_libraries(wetbed_health_proto PUBLIC ${WETBED_PROTO_LIBS})

# Server reflection (grpc.reflection.v1alpha) for the server only: link
# wetbed_grpc_reflection and call grpc::reflection::InitProtoReflectionServerBuilderPlugin().
# The standard health service needs no library of its own: Debian's libgrpc++
# contains it (grpc::EnableDefaultHealthCheckService(true)).
add_library(wetbed_grpc_reflection INTERFACE)
if(WETBED_GRPC_REFLECTION)
  target_link_libraries(wetbed_grpc_reflection INTERFACE wetbed_proto ${WETBED_GRPC_REFLECTION})
  set(WETBED_HAVE_GRPC_REFLECTION ON PARENT_SCOPE)
else()
  target_link_libraries(wetbed_grpc_reflection INTERFACE wetbed_proto)
  set(WETBED_HAVE_GRPC_REFLECTION OFF PARENT_SCOPE)
  message(WARNING "libgrpc++_reflection not found: the server will offer no reflection")
endif()
