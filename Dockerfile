# fcm-people: the detection service (HTTP on 8000, Zenoh on 7447).
#
#   docker build -t fcm-people .
#   docker run --rm -p 8000:8000 -p 7447:7447 fcm-people
#
# Two stages: "build" compiles the Cython kernels (service/core/*.pyx) into a wheel of the project
# (gcc, Cython and setuptools live there only); the runtime image gets the dependencies and that
# wheel, so it holds the built modules and no compiler, Cython or C source.
#
# Python packages come from PyPI, or -- when docker/wheelhouse/ holds wheels -- from there only
# (pip --no-index), for machines where the build cannot reach an index; docker/fetch-wheels.sh
# puts the dependencies and the build requirements (setuptools, Cython) there.  Same file either
# way.  The wheelhouse and the built wheel are bind-mounted into the RUN steps (BuildKit: the
# default builder since Docker 23; DOCKER_BUILDKIT=1 on older engines), so they never become an
# image layer.

# --- build stage: the project's wheel, with the compiled kernels ------------------------------
FROM python:3.11-slim AS build

ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1
# a C compiler and the C library's headers (Python's headers come with the python image)
RUN set -eu; \
    apt-get update; \
    DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends gcc libc6-dev; \
    rm -rf /var/lib/apt/lists/*
COPY pyproject.toml setup.py MANIFEST.in README.md LICENSE /src/
COPY service/ /src/service/
COPY client/ /src/client/
# the shipped models become package data of the wheel (service/models/, see setup.py)
COPY models/ /src/models/
# pip builds in an isolated environment with [build-system]'s requirements, from the wheelhouse
# when it has wheels (pip passes --no-index and --find-links on to that environment)
RUN --mount=type=bind,source=docker/wheelhouse,target=/wheels \
    set -eu; \
    if ls /wheels/*.whl >/dev/null 2>&1; then \
        echo "building the kernels with setuptools and Cython from the wheelhouse"; \
        pip wheel --no-deps --no-index --find-links /wheels --wheel-dir /dist /src; \
    else \
        echo "building the kernels with setuptools and Cython from the package index"; \
        pip wheel --no-deps --wheel-dir /dist /src; \
    fi; \
    ls /dist/fcm_people-*.whl

# --- runtime image ------------------------------------------------------------------------------
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PATH=/opt/venv/bin:$PATH

# --- dependency layer: only pyproject.toml and the lock (and any wheels), so source edits do not
# re-install it; requirements.lock pins every version, as CI installs them
COPY pyproject.toml requirements.lock /src/
RUN --mount=type=bind,source=docker/wheelhouse,target=/wheels \
    set -eu; \
    python -m venv /opt/venv; \
    python -c 'import tomllib; print("\n".join(tomllib.load(open("/src/pyproject.toml", "rb"))["project"]["dependencies"]))' \
        > /src/requirements.txt; \
    if ls /wheels/*.whl >/dev/null 2>&1; then \
        echo "installing from the wheelhouse only"; \
        pip install --no-index --find-links /wheels -c /src/requirements.lock -r /src/requirements.txt; \
    else \
        echo "installing from the package index"; \
        pip install -c /src/requirements.lock -r /src/requirements.txt; \
    fi; \
    rm -rf /src

# --- the project: the wheel built above (kernels and models inside), without dependencies
RUN --mount=type=bind,from=build,source=/dist,target=/dist \
    set -eu; \
    pip install --no-deps --no-index /dist/fcm_people-*.whl; \
    useradd --system --uid 10001 --user-group --no-create-home --home-dir /nonexistent fcm; \
    mkdir -p /var/lib/fcm-people; \
    chown fcm:fcm /var/lib/fcm-people; \
    python -c 'import service.core.labelling; from service.core.loading import load_detector; load_detector()'; \
    fcm-people --help >/dev/null

USER fcm
WORKDIR /var/lib/fcm-people
# The state directory: enrolled target profiles are written to targets/ here (never into the
# installed package); mount a volume to keep them across containers.
VOLUME /var/lib/fcm-people
ENV FCM_PEOPLE_STATE_DIR=/var/lib/fcm-people \
    FCM_PEOPLE_HOST=0.0.0.0 \
    FCM_PEOPLE_PORT=8000 \
    FCM_PEOPLE_ZENOH_MODE=peer \
    FCM_PEOPLE_ZENOH_LISTEN=tcp/0.0.0.0:7447
EXPOSE 8000 7447
HEALTHCHECK --interval=10s --timeout=3s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:%s/healthz' % os.environ.get('FCM_PEOPLE_PORT', '8000'), timeout=2).read()"]
# exec form: the service is PID 1 and gets docker stop's SIGTERM (it exits 143 after a clean shutdown)
ENTRYPOINT ["fcm-people"]
CMD ["serve"]
