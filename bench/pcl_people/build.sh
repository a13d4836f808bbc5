#!/bin/sh
# Build bench/pcl_people/pcl_people (PCL's people detector, the baseline of bench/bench_core.py).
#
# Needs Debian 12's PCL 1.13.  Either the full development package
#     apt-get install -y --no-install-recommends libpcl-dev        (436 packages here: VTK, Qt, JDK, MPI)
# or, much lighter, the runtime libraries plus the headers unpacked locally (no root for the headers):
#     apt-get install -y --no-install-recommends libpcl-people1.13 libpcl-io1.13 libpcl-filters1.13 \
#         libpcl-segmentation1.13 libpcl-kdtree1.13 libpcl-search1.13 libpcl-sample-consensus1.13 \
#         libpcl-octree1.13 libflann1.9 libeigen3-dev libboost-dev
#     bench/pcl_people/build.sh --local-headers    (apt-get download libpcl-dev libvtk9-dev libflann-dev
#                                                   and unpacks their headers into bench/pcl_people/.deps)
# Plain g++: CMake's find_package(PCL) fails without VTK's MPI target.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
out="$here/pcl_people"
lib=/usr/lib/x86_64-linux-gnu
flags="-O2 -std=c++17 -w"
if [ "${1:-}" != "--local-headers" ] && pkg-config --exists pcl_people-1.13 2>/dev/null; then
    # shellcheck disable=SC2046
    g++ $flags "$here/pcl_people.cpp" -o "$out" $(pkg-config --cflags --libs pcl_people-1.13 pcl_io-1.13 \
        pcl_filters-1.13 pcl_segmentation-1.13 pcl_kdtree-1.13 pcl_search-1.13 pcl_sample_consensus-1.13 \
        pcl_octree-1.13) "$lib"/libvtkCommonCore-9.1.so.1
else
    deps="$here/.deps"
    inc="$deps/root/usr/include"
    if [ ! -d "$inc/pcl-1.13" ] || [ ! -d "$inc/vtk-9.1" ] || [ ! -d "$inc/flann" ]; then
        mkdir -p "$deps"
        (cd "$deps" && apt-get download libpcl-dev libvtk9-dev libflann-dev)
        for deb in "$deps"/*.deb; do dpkg -x "$deb" "$deps/root"; done
    fi
    libs=""
    for name in people common io filters segmentation kdtree search sample_consensus octree; do
        so="$lib/libpcl_$name.so.1.13"
        [ -e "$so" ] || { echo "missing $so: install the runtime libraries listed in $0" >&2; exit 1; }
        libs="$libs $so"
    done
    # shellcheck disable=SC2086
    g++ $flags -I"$inc/pcl-1.13" -I"$inc/vtk-9.1" -I"$inc" -I/usr/include/eigen3 "$here/pcl_people.cpp" \
        -o "$out" $libs "$lib"/libvtkCommonCore-9.1.so.1
fi
echo "built $out"
