# The Python package `wetbed` (client/python/wetbed/, pure Python over
# Debian's python3-grpcio and python3-protobuf), assembled in
# build/python/wetbed/: its sources copied, and the gRPC stubs of
# proto/wetbed/v1/wetbed.proto generated into its subpackage wetbed/v1/ by
# protoc and grpc_python_plugin (protobuf-compiler, protobuf-compiler-grpc),
# unchanged: their own imports (`from wetbed.v1 import wetbed_pb2`) find
# them there, and they are the very modules proto/README.md's command writes.
# Only wetbed.proto: a generated grpc/health/v1 would sit under grpcio's own
# `grpc` package (and grpcio-health-checking's descriptors), so the package
# has none. Debian 12's python3-grpc-tools (1.14.1) is not used: its protoc
# refuses proto3 `optional`, which the API uses.
#
#   PYTHONPATH=build/python /usr/bin/python3 -c "import wetbed"
find_program(WETBED_PYTHON_PROTOC protoc)
find_program(WETBED_GRPC_PYTHON_PLUGIN grpc_python_plugin)
if(NOT WETBED_PYTHON_PROTOC OR NOT WETBED_GRPC_PYTHON_PLUGIN)
  message(WARNING "protoc or grpc_python_plugin (Debian: protobuf-compiler-grpc) not found: "
                  "no Python package in build/python")
  return()
endif()

set(WETBED_PYTHON_DIR ${CMAKE_BINARY_DIR}/python)
set(package_sources
    wetbed/__init__.py wetbed/_client.py wetbed/_convert.py wetbed/_download.py wetbed/_errors.py
    wetbed/v1/__init__.py)
set(package_files)
foreach(source ${package_sources})
  add_custom_command(
    OUTPUT ${WETBED_PYTHON_DIR}/${source}
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${CMAKE_CURRENT_SOURCE_DIR}/${source} ${WETBED_PYTHON_DIR}/${source}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${source}
    COMMENT "Python package: ${source}"
    VERBATIM)
  list(APPEND package_files ${WETBED_PYTHON_DIR}/${source})
endforeach()

set(proto_dir ${PROJECT_SOURCE_DIR}/proto)
set(stubs ${WETBED_PYTHON_DIR}/wetbed/v1/wetbed_pb2.py ${WETBED_PYTHON_DIR}/wetbed/v1/wetbed_pb2_grpc.py)
add_custom_command(
  OUTPUT ${stubs}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${WETBED_PYTHON_DIR}
  COMMAND ${WETBED_PYTHON_PROTOC} --proto_path=${proto_dir} --python_out=${WETBED_PYTHON_DIR}
          --grpc_out=${WETBED_PYTHON_DIR} --plugin=protoc-gen-grpc=${WETBED_GRPC_PYTHON_PLUGIN}
          wetbed/v1/wetbed.proto
  WORKING_DIRECTORY ${proto_dir}
  DEPENDS ${proto_dir}/wetbed/v1/wetbed.proto
  COMMENT "Generating Python stubs from proto/wetbed/v1/wetbed.proto"
  VERBATIM)

add_custom_target(wetbed_python ALL DEPENDS ${package_files} ${stubs})
