# A project of its own that uses an installed dedode:
#   cmake --install build --prefix /opt/dedode
#   cmake -S examples/match_two_images -B /tmp/ex -DCMAKE_PREFIX_PATH=/opt/dedode && cmake --build /tmp/ex
cmake_minimum_required(VERSION 3.18)
project(match_two_images LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
find_package(dedode 0.1 REQUIRED)
add_executable(match_two_images main.cc)
target_link_libraries(match_two_images PRIVATE dedode::core)
