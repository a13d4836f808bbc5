# fcm-people: the detection service (HTTP on 8000, Zenoh on 7447).
#
#   docker build -t fcm-people .
#   docker run --rm -p 8000:8000 -p 7447:7447 fcm-people
#
# Python dependencies come from PyPI, or -- when docker/wheelhouse/ holds wheels -- from there only
# (pip --no-index), for machines where the build cannot reach an index.  Same file either way.
# The wheelhouse is bind-mounted into the RUN steps (BuildKit: the default builder since Docker 23;
# DOCKER_BUILDKIT=1 on older engines), so its wheels never become an image layer.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PATH=/opt/venv/bin:$PATH

# --- dependency layer: only pyproject.toml (and any wheels), so source edits do not re-install it
COPY pyproject.toml /src/pyproject.toml
RUN --mount=type=bind,source=docker/wheelhouse,target=/wheels \
    set -eu; \
    python -m venv /opt/venv; \
    python -c 'import tomllib; print("\n".join(tomllib.load(open("/src/pyproject.toml", "rb"))["project"]["dependencies"]))' \
        > /src/requirements.txt; \
    if ls /wheels/*.whl >/dev/null 2>&1; then \
        echo "installing from the wheelhouse only"; \
        pip install --no-index --find-links /wheels -r /src/requirements.txt; \
    else \
        echo "installing from the package index"; \
        pip install -r /src/requirements.txt; \
    fi

# --- the project itself, without dependencies; models at a fixed path
COPY README.md LICENSE /src/
COPY service/ /src/service/
COPY client/ /src/client/
COPY models/ /opt/fcm-people/models/
RUN --mount=type=bind,source=docker/wheelhouse,target=/wheels \
    set -eu; \
    if ls /wheels/*.whl >/dev/null 2>&1; then \
        pip install --no-deps --no-index --find-links /wheels /src; \
    else \
        pip install --no-deps /src; \
    fi; \
    rm -rf /src; \
    useradd --system --uid 10001 --user-group --no-create-home --home-dir /nonexistent fcm; \
    mkdir -p /opt/fcm-people/models/targets; \
    chown fcm:fcm /opt/fcm-people/models/targets; \
    fcm-people --help >/dev/null

USER fcm
WORKDIR /opt/fcm-people
# Enrolled target profiles are written here: mount a volume to keep them across containers.
VOLUME /opt/fcm-people/models/targets
ENV FCM_PEOPLE_MODELS=/opt/fcm-people/models \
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
