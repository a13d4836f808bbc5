#!/usr/bin/env bash
# The deployment test: build the Docker image, run it, wait for its healthcheck, send a real frame
# over HTTP and over Zenoh from the host, stop it.  Optionally (FCM_DOCKER_COMPOSE=1) the same
# through compose.yaml with a locally built stand-in for the eclipse/zenoh router.
#
#   sudo PYTHON=/path/to/venv/bin/python bash .ci/docker-test.sh
#
# Needs root (it installs Debian's docker.io and debootstrap when missing and starts its own
# dockerd) and the Debian mirror named in apt's sources.  No image registry is needed: the base
# image python:3.11-slim is made locally with debootstrap when the engine does not have it
# (cached in $FCM_DOCKER_CACHE, default /var/cache/fcm-people), and the Python dependencies and
# build requirements are downloaded on the host into the build context's docker/wheelhouse/ (the
# Dockerfile then installs them, and compiles the kernels in its build stage, with pip --no-index).
# It checks that the runtime image holds the compiled kernels and no compiler, Cython or C source.
# Everything it starts -- dockerd, containers, images -- goes on exit.
#
# Environment: PYTHON (host interpreter with the project installed, default python),
# FCM_DOCKER_CACHE, FCM_DOCKER_COMPOSE (1: also test compose.yaml; default 0),
# FCM_DOCKER_KEEP_TMP (1: keep the temporary directory for a post-mortem).
set -euo pipefail
cd "$(dirname "$0")/.."
REPO="$(pwd)"

PYTHON="${PYTHON:-python}"
CACHE="${FCM_DOCKER_CACHE:-/var/cache/fcm-people}"
COMPOSE_CHECK="${FCM_DOCKER_COMPOSE:-0}"
BASE_IMAGE="python:3.11-slim"
BASE_RECIPE="bookworm-minbase-python3-headers-v2"  # bump when the stand-in recipe below changes
RUN_ID="fcmci$$"
IMAGE="fcm-people:${RUN_ID}"

START_ALL=$(date +%s.%N)
PHASE="" PHASE_START="" SUMMARY=""
TMP="" DOCKERD_PID="" DOCKER="" CONTAINER="" IMPORTED_BASE=0 COMPOSE_PROJECT="" HAD_DOCKER0=1

now() { date +%s.%N; }
secs() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }
end_phase() {
    if [[ -n "$PHASE" ]]; then
        local took; took=$(secs "$PHASE_START" "$(now)")
        echo "-- ${PHASE}: ${took} s"
        SUMMARY+=$(printf '\n  %-40s %7s s' "$PHASE" "$took")
        PHASE=""
    fi
}
phase() {
    end_phase
    PHASE="$1" PHASE_START=$(now)
    echo
    echo "== [docker-test +$(secs "$START_ALL" "$PHASE_START") s] $1"
}
die() {
    echo "docker-test: FAIL${PHASE:+ (${PHASE})}: $*" >&2
    exit 1
}
# wait_for SECONDS WHAT COMMAND...: run COMMAND every 0.5 s until it succeeds, or die after SECONDS
wait_for() {
    local limit="$1" what="$2"; shift 2
    local deadline=$(( SECONDS + limit ))
    until "$@" >/dev/null 2>&1; do
        (( SECONDS < deadline )) || die "${what}: not within ${limit} s"
        sleep 0.5
    done
}

cleanup() {
    local status=$?
    set +e
    trap - EXIT INT TERM
    if [[ -n "$DOCKER" && -n "$DOCKERD_PID" ]] && kill -0 "$DOCKERD_PID" 2>/dev/null; then
        if [[ -n "$COMPOSE_PROJECT" ]]; then
            (cd "$TMP/context" && timeout 60 docker-compose -p "$COMPOSE_PROJECT" down --volumes --timeout 10 >/dev/null 2>&1)
        fi
        local ids; ids=$(timeout 20 "$DOCKER" ps -aq --filter "label=fcm-people-ci=${RUN_ID}")
        [[ -z "$ids" ]] || timeout 60 "$DOCKER" rm -f $ids >/dev/null 2>&1
        [[ -z "$CONTAINER" ]] || timeout 30 "$DOCKER" rm -f "$CONTAINER" >/dev/null 2>&1
        local images; images=$(timeout 20 "$DOCKER" images -q --filter "label=fcm-people-ci=${RUN_ID}" | sort -u)
        [[ -z "$images" ]] || timeout 60 "$DOCKER" rmi -f $images >/dev/null 2>&1
        timeout 30 "$DOCKER" rmi -f "$IMAGE" "eclipse/zenoh:latest" "fcm-people:latest" >/dev/null 2>&1
        (( IMPORTED_BASE == 0 )) || timeout 30 "$DOCKER" rmi -f "$BASE_IMAGE" >/dev/null 2>&1
    fi
    if [[ -n "$DOCKERD_PID" ]]; then
        kill -TERM "$DOCKERD_PID" 2>/dev/null
        local i
        for i in $(seq 1 40); do kill -0 "$DOCKERD_PID" 2>/dev/null || break; sleep 0.5; done
        if kill -0 "$DOCKERD_PID" 2>/dev/null; then
            echo "docker-test: dockerd did not stop within 20 s: killing it" >&2
            kill -KILL "$DOCKERD_PID" 2>/dev/null
        fi
        # the containerd that this dockerd started (its pid file lives in our exec root)
        local cpid
        cpid=$(cat "$TMP/exec/containerd/containerd.pid" 2>/dev/null)
        [[ -z "$cpid" ]] || ! kill -0 "$cpid" 2>/dev/null || kill -TERM "$cpid" 2>/dev/null
        # the default bridge this dockerd made (its iptables chains stay, as after any dockerd)
        (( HAD_DOCKER0 )) || ! ip link show docker0 >/dev/null 2>&1 || ip link delete docker0 2>/dev/null
        echo "docker-test: dockerd ${DOCKERD_PID} stopped"
    fi
    if [[ -n "$TMP" && -d "$TMP" ]]; then
        # unmount whatever the engine left mounted under our directory before removing it
        awk -v t="$TMP" '$2 ~ "^"t {print $2}' /proc/mounts | sort -r | while read -r m; do umount -l "$m"; done
        if [[ "${FCM_DOCKER_KEEP_TMP:-0}" == 1 ]]; then
            echo "docker-test: kept $TMP"
        else
            rm -rf "$TMP"
        fi
    fi
    end_phase 2>/dev/null
    if (( status == 0 )); then
        echo
        echo "docker-test: phase timings${SUMMARY}"
        echo "docker-test: PASSED in $(secs "$START_ALL" "$(now)") s"
    else
        echo "docker-test: FAILED (exit ${status}) after $(secs "$START_ALL" "$(now)") s" >&2
    fi
    exit "$status"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

# ------------------------------------------------------------------------------------------------
phase "preflight"
[[ "$(id -u)" == 0 ]] || die "needs root: it installs docker.io and starts its own dockerd (run it with sudo)"
command -v "$PYTHON" >/dev/null || die "PYTHON=${PYTHON} not found (give the venv's python)"
"$PYTHON" -c 'import sys, zenoh, httpx, cv2, client.wire, service.cli; assert sys.version_info[:2] >= (3, 11)' \
    2>/dev/null || die "${PYTHON} lacks the project (pip install -e .) or is older than Python 3.11"
echo "host python: $("$PYTHON" -c 'import sys; print(sys.executable, sys.version.split()[0])')"

# the Debian mirror that apt's sources name (deb822 .sources or one-line sources.list)
apt_uris() {
    {
        cat /etc/apt/sources.list.d/*.sources 2>/dev/null | awk 'tolower($1) == "uris:" { for (i = 2; i <= NF; i++) print $i }'
        cat /etc/apt/sources.list /etc/apt/sources.list.d/*.list 2>/dev/null \
            | awk '$1 == "deb" { for (i = 2; i <= NF; i++) if ($i !~ /^\[/ && $i !~ /\]$/) { print $i; break } }'
    } | awk '!seen[$0]++'
}
MIRROR=$(apt_uris | grep -v -- '-security' | grep -E '^https?://' | head -n 1 || true)
SECURITY=$(apt_uris | grep -- '-security' | grep -E '^https?://' | head -n 1 || true)
[[ -n "$MIRROR" ]] || die "no Debian mirror in /etc/apt/sources.list or /etc/apt/sources.list.d/*.sources"
echo "Debian mirror: ${MIRROR}${SECURITY:+ (security: ${SECURITY})}"

# ------------------------------------------------------------------------------------------------
phase "install docker.io, debootstrap"
missing=()
dpkg-query -W -f='${Status}' docker.io 2>/dev/null | grep -q "install ok installed" || missing+=(docker.io)
command -v debootstrap >/dev/null || missing+=(debootstrap)
if (( ${#missing[@]} )); then
    echo "installing ${missing[*]}"
    export DEBIAN_FRONTEND=noninteractive
    timeout 300 apt-get update -qq || die "apt-get update failed: is the Debian mirror ${MIRROR} reachable?"
    timeout 600 apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null \
        || die "apt-get install ${missing[*]} failed (see above)"
fi
# Debian's docker CLI (20.10) builds with BuildKit by itself; a newer CLI elsewhere on PATH may
# need the buildx plugin for that, so use the one that came with the daemon.
DOCKER=/usr/bin/docker
[[ -x "$DOCKER" ]] || DOCKER=$(command -v docker) || die "docker.io is installed but has no docker CLI"
command -v dockerd >/dev/null || die "docker.io is installed but dockerd is not on PATH"
echo "$("$DOCKER" --version); $(dockerd --version)"

# ------------------------------------------------------------------------------------------------
phase "start dockerd"
TMP=$(mktemp -d /tmp/fcm-docker.XXXXXX)
mkdir -p "$TMP/data" "$TMP/exec"
export DOCKER_HOST="unix://$TMP/docker.sock"
command -v ip >/dev/null && ! ip link show docker0 >/dev/null 2>&1 && HAD_DOCKER0=0
dockerd --data-root "$TMP/data" --exec-root "$TMP/exec" --pidfile "$TMP/dockerd.pid" \
    --host "$DOCKER_HOST" >"$TMP/dockerd.log" 2>&1 &
DOCKERD_PID=$!
deadline=$(( SECONDS + 60 ))
until "$DOCKER" info >/dev/null 2>&1; do
    if ! kill -0 "$DOCKERD_PID" 2>/dev/null; then
        tail -n 30 "$TMP/dockerd.log" >&2
        DOCKERD_PID=""
        die "dockerd exited at start (its log is above)"
    fi
    (( SECONDS < deadline )) || { tail -n 30 "$TMP/dockerd.log" >&2; die "dockerd did not answer within 60 s"; }
    sleep 0.5
done
echo "dockerd ${DOCKERD_PID} up on ${DOCKER_HOST} (storage driver $("$DOCKER" info -f '{{.Driver}}'))"

# ------------------------------------------------------------------------------------------------
phase "base image ${BASE_IMAGE}"
if "$DOCKER" image inspect "$BASE_IMAGE" >/dev/null 2>&1; then
    echo "${BASE_IMAGE} is already in the engine: using it"
else
    tarball="$CACHE/python-3.11-slim-standin.tar"
    stamp="${BASE_RECIPE} ${MIRROR}"
    if [[ -s "$tarball" && "$(cat "$tarball.stamp" 2>/dev/null)" == "$stamp" ]]; then
        echo "cached stand-in rootfs: ${tarball} ($(du -h "$tarball" | cut -f1))"
    else
        echo "making a stand-in for ${BASE_IMAGE}: debootstrap bookworm from ${MIRROR}, then Python 3.11"
        mkdir -p "$CACHE"
        rootfs="$TMP/rootfs"
        timeout 600 debootstrap --variant=minbase bookworm "$rootfs" "$MIRROR" >"$TMP/debootstrap.log" 2>&1 \
            || { tail -n 30 "$TMP/debootstrap.log" >&2; die "debootstrap from ${MIRROR} failed (log above)"; }
        {
            echo "deb ${MIRROR} bookworm main"
            echo "deb ${MIRROR} bookworm-updates main"
            [[ -z "$SECURITY" ]] || echo "deb ${SECURITY} bookworm-security main"
        } >"$rootfs/etc/apt/sources.list"
        in_root=(chroot "$rootfs" /usr/bin/env -i PATH=/usr/sbin:/usr/bin:/sbin:/bin
                 DEBIAN_FRONTEND=noninteractive LANG=C.UTF-8)
        timeout 300 "${in_root[@]}" apt-get update -qq || die "apt-get update in the stand-in rootfs failed"
        timeout 600 "${in_root[@]}" apt-get install -y -qq --no-install-recommends \
            python3 python3-venv python3-pip ca-certificates >"$TMP/chroot-apt.log" 2>&1 \
            || { tail -n 30 "$TMP/chroot-apt.log" >&2; die "apt-get install python3 in the stand-in rootfs failed"; }
        # python, pip in /usr/local/bin as in the official image: a venv at /usr/local (pip
        # installs as root there, PEP 668 does not apply, Debian's own python3 stays untouched)
        "${in_root[@]}" /usr/bin/python3 -m venv /usr/local || die "python3 -m venv /usr/local failed in the rootfs"
        "${in_root[@]}" /usr/local/bin/python -c 'import sys; assert sys.version_info[:2] == (3, 11), sys.version'
        # Python's headers, which the official image has (the build stage compiles the kernels
        # against them): the files of Debian's libpython3.11-dev alone, not its -dev dependencies
        # (libc6-dev and more), so that the runtime image gains nothing a compiler would use
        "${in_root[@]}" sh -c 'cd /tmp && apt-get download -qq libpython3.11-dev 2>/dev/null \
            && dpkg-deb -x libpython3.11-dev_*.deb /tmp/dev && cp -a /tmp/dev/usr/include/. /usr/include/ \
            && rm -rf /tmp/dev /tmp/libpython3.11-dev_*.deb' || die "could not add Python's headers to the rootfs"
        "${in_root[@]}" /usr/local/bin/python -c 'import os, sysconfig; assert os.path.isfile(os.path.join(sysconfig.get_path("include"), "Python.h"))' \
            || die "no Python.h where the rootfs's python looks for it"
        "${in_root[@]}" apt-get clean
        rm -rf "$rootfs"/var/lib/apt/lists/* "$rootfs"/var/cache/apt/*.bin "$rootfs"/etc/resolv.conf \
            "$rootfs"/etc/hostname "$rootfs"/tmp/* "$rootfs"/var/log/*.log
        tar -C "$rootfs" --numeric-owner -cf "$tarball.tmp" .
        mv "$tarball.tmp" "$tarball"
        echo "$stamp" >"$tarball.stamp"
        rm -rf "$rootfs"
        echo "cached ${tarball} ($(du -h "$tarball" | cut -f1))"
    fi
    "$DOCKER" import \
        --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
        --change 'ENV LANG=C.UTF-8' \
        --change 'CMD ["python3"]' \
        "$tarball" "$BASE_IMAGE" >/dev/null
    IMPORTED_BASE=1
    echo "imported ${BASE_IMAGE}: $("$DOCKER" run --rm "$BASE_IMAGE" python -c 'import sys; print("Python", sys.version.split()[0])')"
fi

# ------------------------------------------------------------------------------------------------
phase "wheelhouse (host pip download)"
# a copy of the build context, so that the work tree never holds the downloaded wheels
CONTEXT="$TMP/context"
mkdir -p "$CONTEXT"
cp -a Dockerfile .dockerignore compose.yaml pyproject.toml requirements.lock setup.py MANIFEST.in README.md LICENSE service client models docker \
    "$CONTEXT"/
rm -f "$CONTEXT"/docker/wheelhouse/*.whl
PYTHON="$PYTHON" timeout 600 bash docker/fetch-wheels.sh "$CONTEXT/docker/wheelhouse" \
    || die "could not download the dependencies' wheels (Python 3.11, manylinux x86-64) on the host"

# ------------------------------------------------------------------------------------------------
phase "docker build"
DOCKER_BUILDKIT=1 timeout 900 "$DOCKER" build --progress=plain \
    --label "fcm-people-ci=${RUN_ID}" -t "$IMAGE" "$CONTEXT" >"$TMP/build.log" 2>&1 \
    || { tail -n 40 "$TMP/build.log" >&2; die "docker build failed (end of its log above)"; }
grep -E '^#[0-9]+ [0-9.]+ (building the kernels|installing) (with setuptools and Cython )?from the (wheelhouse|package index)' \
    "$TMP/build.log" | sed -E 's/^#[0-9]+ [0-9.]+ /build: /' | sort -u || true
"$DOCKER" history --format '{{.Size}}\t{{.CreatedBy}}' "$IMAGE" | awk -F'\t' '$1 !~ /^0B/ { printf "  layer %8s  %.90s\n", $1, $2 }' 
echo "image ${IMAGE}: $("$DOCKER" image inspect -f '{{.Size}}' "$IMAGE" | awk '{ printf "%.0f MB", $1 / 1e6 }'), user $("$DOCKER" image inspect -f '{{.Config.User}}' "$IMAGE")"
[[ "$("$DOCKER" image inspect -f '{{.Config.User}}' "$IMAGE")" != "" ]] || die "the image runs as root"
# the compiled kernels (service/core/*.pyx), built in the build stage, and nothing of the build:
# no compiler, no Cython, no C source
shipped=$("$DOCKER" run --rm --entrypoint python "$IMAGE" -c '
import importlib, importlib.util, pathlib, shutil, service.core
import service.core.labelling  # refuses a kernel built from another _segment.pyx
core = pathlib.Path(service.core.__file__).parent
kernels = [importlib.import_module(f"service.core.{p.stem}").__file__ for p in sorted(core.glob("*.pyx"))]
tools = [name for name in ("cc", "gcc", "x86_64-linux-gnu-gcc", "cython") if shutil.which(name)]
print(" ".join(pathlib.Path(k).name for k in kernels) or "-")
print(" ".join(k for k in kernels if not k.endswith(".so")) or "-")
print(" ".join(tools) or "-")
print("Cython" if importlib.util.find_spec("Cython") else "-")
print(" ".join(str(p) for p in core.rglob("*.c")) or "-")
') || die "the image cannot import its compiled kernels"
{ read -r kernels; read -r uncompiled; read -r tools; read -r cython; read -r csource; } <<<"$shipped"
echo "kernels in ${IMAGE}: ${kernels}"
[[ "$kernels" == *_segment.* ]] || die "no service.core._segment in the image"
[[ "$uncompiled" == - ]] || die "kernels that are not compiled modules: ${uncompiled}"
[[ "$tools" == - ]] || die "the runtime image has a compiler or Cython on PATH: ${tools}"
[[ "$cython" == - ]] || die "the runtime image has Cython installed"
[[ "$csource" == - ]] || die "the runtime image has C sources: ${csource}"
echo "runtime image: no compiler, no Cython, no C source"

# ------------------------------------------------------------------------------------------------
phase "run the container, wait until healthy"
free_port() { "$PYTHON" -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
HTTP_PORT=$(free_port)
ZENOH_PORT=$(free_port)
while [[ "$ZENOH_PORT" == "$HTTP_PORT" ]]; do ZENOH_PORT=$(free_port); done
CONTAINER="fcm-people-${RUN_ID}"
# the image's own healthcheck command, checked every second instead of every 10 s
"$DOCKER" run -d --name "$CONTAINER" --label "fcm-people-ci=${RUN_ID}" \
    -p "127.0.0.1:${HTTP_PORT}:8000" -p "127.0.0.1:${ZENOH_PORT}:7447" \
    --health-interval 1s "$IMAGE" >/dev/null
echo "container ${CONTAINER}: HTTP 127.0.0.1:${HTTP_PORT} -> 8000, Zenoh 127.0.0.1:${ZENOH_PORT} -> 7447"
health() { "$DOCKER" inspect -f '{{.State.Health.Status}}' "$CONTAINER" 2>/dev/null; }
deadline=$(( SECONDS + 90 ))
until [[ "$(health)" == healthy ]]; do
    if [[ "$("$DOCKER" inspect -f '{{.State.Running}}' "$CONTAINER")" != true ]]; then
        "$DOCKER" logs --tail 40 "$CONTAINER" >&2
        die "the container exited before it was healthy (its log is above)"
    fi
    if (( SECONDS >= deadline )); then
        "$DOCKER" logs --tail 40 "$CONTAINER" >&2
        die "the container was not healthy within 90 s (status $(health); its log is above)"
    fi
    sleep 0.5
done
echo "healthy after $(secs "$PHASE_START" "$(now)") s"

# ------------------------------------------------------------------------------------------------
phase "real frame over HTTP and Zenoh"
timeout 180 "$PYTHON" docker/check_deployment.py --http "http://127.0.0.1:${HTTP_PORT}" \
    --zenoh "tcp/127.0.0.1:${ZENOH_PORT}" --robot ci --timeout 30 \
    || { "$DOCKER" logs --tail 40 "$CONTAINER" >&2; die "the deployment check failed (service log above)"; }
metrics=$("$PYTHON" -c 'import sys, httpx; print(httpx.get(sys.argv[1], timeout=10).text)' "http://127.0.0.1:${HTTP_PORT}/metrics")
echo "$metrics" | grep -E '^fcm_people_[a-z_]+_total\{' | grep -E 'robot="(ci|http)"' | head -n 8 | sed 's/^/  metrics: /' || true

# ------------------------------------------------------------------------------------------------
phase "docker stop"
stop_start=$(now)
timeout 60 "$DOCKER" stop -t 20 "$CONTAINER" >/dev/null || die "docker stop failed"
took=$(secs "$stop_start" "$(now)")
code=$("$DOCKER" inspect -f '{{.State.ExitCode}}' "$CONTAINER")
"$DOCKER" logs --tail 5 "$CONTAINER" 2>&1 | sed 's/^/  log: /'
echo "stopped in ${took} s, exit code ${code}"
[[ "$code" == 0 || "$code" == 143 ]] || die "exit code ${code} after docker stop (0 or 143 expected; 137 = killed)"
awk -v t="$took" 'BEGIN { exit !(t < 10) }' || die "docker stop took ${took} s (more than 10 s: SIGTERM not handled?)"

# ------------------------------------------------------------------------------------------------
if [[ "$COMPOSE_CHECK" == 1 ]]; then
    phase "compose.yaml with a stand-in router"
    if ! command -v docker-compose >/dev/null; then
        timeout 600 apt-get install -y -qq --no-install-recommends docker-compose >/dev/null \
            || die "apt-get install docker-compose failed"
    fi
    # eclipse/zenoh cannot be pulled here: a local image of that name runs a Python router session
    "$DOCKER" tag "$IMAGE" fcm-people:latest
    DOCKER_BUILDKIT=1 timeout 300 "$DOCKER" build -q --label "fcm-people-ci=${RUN_ID}" \
        --build-arg BASE="$IMAGE" -t eclipse/zenoh:latest "$CONTEXT/docker/zenoh-router" >/dev/null \
        || die "building the zenoh router stand-in failed"
    COMPOSE_PROJECT="${RUN_ID}"
    # compose.yaml as it is, its published ports moved to free ones through its own variables
    export FCM_PEOPLE_HTTP_PORT ZENOH_PORT
    FCM_PEOPLE_HTTP_PORT=$(free_port)
    ZENOH_PORT=$(free_port)
    compose() { (cd "$CONTEXT" && timeout 180 docker-compose -p "$COMPOSE_PROJECT" -f compose.yaml "$@"); }
    up_start=$(now)
    compose up -d --no-build >"$TMP/compose.log" 2>&1 || { cat "$TMP/compose.log" >&2; die "docker-compose up failed"; }
    svc=$(compose ps -q fcm-people)
    deadline=$(( SECONDS + 90 ))
    until [[ "$("$DOCKER" inspect -f '{{.State.Health.Status}}' "$svc")" == healthy ]]; do
        (( SECONDS < deadline )) || { compose logs --tail 30 >&2; die "compose: fcm-people not healthy within 90 s"; }
        sleep 0.5
    done
    echo "compose: $(docker-compose --version | cut -d, -f1); fcm-people healthy $(secs "$up_start" "$(now)") s after up; robots -> router 127.0.0.1:${ZENOH_PORT}"
    timeout 180 "$PYTHON" docker/check_deployment.py --http "http://127.0.0.1:${FCM_PEOPLE_HTTP_PORT}" \
        --zenoh "tcp/127.0.0.1:${ZENOH_PORT}" --zenoh-mode client --robot robot7 --timeout 30 \
        || { compose logs --tail 30 >&2; die "the check through the router failed (logs above)"; }
    compose down --timeout 15 >/dev/null 2>&1 || die "docker-compose down failed"
    COMPOSE_PROJECT=""
fi

end_phase
