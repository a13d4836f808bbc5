#!/usr/bin/env bash
# Download the project's Python dependencies and its build requirements (pyproject.toml's
# [build-system] requires: setuptools and Cython, for the kernel; plus wheel) as wheels for the
# image (CPython 3.11, Linux x86-64, glibc >= 2.36 as in Debian bookworm) into a wheelhouse, by
# default docker/wheelhouse/, so that `docker build` installs and compiles with pip --no-index on
# a machine whose builds reach no index.
#
#   PYTHON=.venv/bin/python docker/fetch-wheels.sh [DEST]
#
# PYTHON (default python) is the interpreter whose pip downloads; its installed versions pin the
# download (pip freeze as constraints), so the image computes with the same numpy/OpenCV/SciPy.
# A build requirement is pinned to PYTHON's version when that one satisfies [build-system];
# otherwise (an older setuptools, no Cython) to the newest that does, which is what pip's isolated
# build of `pip install -e .` took on the host.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python}"
DEST="${1:-docker/wheelhouse}"
mkdir -p "$DEST"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$PYTHON" - pyproject.toml >"$work/requirements.txt" <<'PY'
import sys, tomllib
print("\n".join(tomllib.load(open(sys.argv[1], "rb"))["project"]["dependencies"]))
PY
# the build requirements, one per line, each pinned to PYTHON's version when it satisfies them
"$PYTHON" - pyproject.toml >"$work/build-requirements.txt" <<'PY'
import sys, tomllib
from importlib import metadata
try:
    from packaging.requirements import Requirement
except ImportError:  # pip's own copy
    from pip._vendor.packaging.requirements import Requirement
for text in [*tomllib.load(open(sys.argv[1], "rb"))["build-system"]["requires"], "wheel"]:
    requirement = Requirement(text)
    try:
        version = metadata.version(requirement.name)
    except metadata.PackageNotFoundError:
        version = None
    pinned = version is not None and requirement.specifier.contains(version, prereleases=True)
    print(f"{requirement.name}=={version}" if pinned else text)
PY
build_names=$(sed -E 's/[^A-Za-z0-9_.-].*//' "$work/build-requirements.txt" | paste -sd'|')
"$PYTHON" -m pip freeze --exclude-editable 2>/dev/null \
    | grep -E '^[A-Za-z0-9_.-]+==' | grep -viE "^(pip|${build_names})==" >"$work/constraints.txt" || true
# every manylinux tag that glibc 2.36 runs: pip does not widen a given --platform to older tags
platforms=()
for minor in $(seq 5 36); do platforms+=(--platform "manylinux_2_${minor}_x86_64"); done
platforms+=(--platform manylinux2014_x86_64 --platform manylinux2010_x86_64 --platform manylinux1_x86_64)
if ! "$PYTHON" -m pip download --dest "$DEST" --only-binary=:all: \
        --python-version 3.11 --implementation cp --abi cp311 "${platforms[@]}" \
        -c "$work/constraints.txt" -r "$work/requirements.txt" -r "$work/build-requirements.txt" \
        >"$work/log" 2>&1; then
    grep -v 'is ignored: it is neither a file nor a directory' "$work/log" | tail -n 30 >&2
    echo "fetch-wheels: pip download failed (above)" >&2
    exit 1
fi
echo "fetch-wheels: $(ls "$DEST"/*.whl | wc -l) wheels in $DEST ($(du -sh "$DEST" | cut -f1));" \
    "build requirements: $(cd "$DEST" && ls setuptools-*.whl [Cc]ython-*.whl wheel-*.whl 2>/dev/null \
        | sed -E 's/^([A-Za-z]+)-([^-]+)-.*/\1 \2/' | paste -sd, | sed 's/,/, /g')"
