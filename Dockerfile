# syntax=docker/dockerfile:1
# wispsim dashboard image: `panel serve app` on 0.0.0.0:5006. Build, run and configure: docs/docker.md.
# Pin the base by tag here; for reproducible builds also pin the digest (docs/docker.md, "Upgrade").
ARG PYTHON_IMAGE=python:3.11.13-slim-bookworm

# ---- build stage: a venv with exactly the locked runtime pins, then the package (no deps) --------
FROM ${PYTHON_IMAGE} AS build
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1 \
    PYTHONDONTWRITEBYTECODE=1
WORKDIR /src
RUN python -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH
# requirements.lock holds the pins the project is tested with. The test-only pins (pytest, playwright,
# hadolint, ...) and the optional extras (pyarrow: parquet output) listed in docker/lock-exclude.txt are
# filtered out; every other line installs as pinned. The packages' own test suites (~110 MB) are removed.
COPY requirements.lock docker/lock-exclude.txt ./
RUN grep -v -i -E -f lock-exclude.txt requirements.lock > runtime.lock \
 && pip install --no-cache-dir --require-virtualenv -r runtime.lock
COPY pyproject.toml README.md ./
COPY wispsim/ wispsim/
RUN pip install --no-cache-dir --require-virtualenv --no-deps . \
 && pip check \
 && find /opt/venv/lib -depth -type d -name tests -exec rm -rf {} + \
 && python -c "import wispsim.cli, wispsim.login, dask.distributed, panel, holoviews"

# ---- runtime stage: the venv, the app and its assets, the entrypoint; nothing else ---------------
FROM ${PYTHON_IMAGE}
LABEL org.opencontainers.image.title="wispsim" \
      org.opencontainers.image.description="Flexible boom deployment from a rotating spacecraft: dashboard"
RUN groupadd --system --gid 10001 wispsim \
 && useradd --system --uid 10001 --gid 10001 --create-home --home-dir /home/wispsim \
      --shell /usr/sbin/nologin wispsim \
 && mkdir -p /data \
 && chown 10001:10001 /data
COPY --from=build /opt/venv /opt/venv
WORKDIR /opt/wispsim
COPY app/ app/
COPY assets/ assets/
COPY docker/serve.sh docker/serve.sh
COPY docker/login.html docker/logout.html docker/auth-error.html docker/

# Defaults of every setting (docs/docker.md has the table); override with `docker run -e NAME=value`.
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    BOKEH_RESOURCES=server \
    WISPSIM_ADDRESS=0.0.0.0 \
    WISPSIM_PORT=5006 \
    WISPSIM_ALLOW_WEBSOCKET_ORIGIN=localhost:5006 \
    WISPSIM_NUM_THREADS=0 \
    WISPSIM_PROCS=1 \
    WISPSIM_CHECK_UNUSED_SESSIONS_MS=5000 \
    WISPSIM_UNUSED_SESSION_LIFETIME_MS=15000 \
    WISPSIM_WEBSOCKET_MAX_MESSAGE_BYTES=10485760 \
    WISPSIM_LIBRARY=/data/wispsim-library.sqlite3 \
    WISPSIM_CACHE=/data/cache \
    WISPSIM_LOG_LEVEL=info \
    WISPSIM_AUTH=none \
    WISPSIM_USERS_FILE=/run/secrets/wispsim-users

USER 10001:10001
VOLUME ["/data"]
EXPOSE 5006
# Liveness: answers 200 while the server's event loop runs. Exec form: python reads the port itself.
HEALTHCHECK --interval=30s --timeout=10s --start-period=60s --retries=3 \
  CMD ["python", "-c", "import os, urllib.request; urllib.request.urlopen('http://127.0.0.1:' + os.environ.get('WISPSIM_PORT', '5006') + '/liveness', timeout=8)"]
STOPSIGNAL SIGTERM
CMD ["/opt/wispsim/docker/serve.sh"]
