# wispsim for a team: the dashboard, and (profile "sweeps") a Dask scheduler and workers from the
# same image. docs/docker.md explains every setting. Works with compose v2 (`docker compose`) and v1
# (`docker-compose` 1.29, which refuses a top-level `name:`: the project is named by -p or the folder).
#   docker compose -p wispsim up -d --build
#   WISPSIM_DASK_SCHEDULER=tcp://dask-scheduler:8786 docker compose -p wispsim --profile sweeps up -d --build

x-image: &image
  image: "${WISPSIM_IMAGE:-wispsim:latest}"
  build:                # every service names the same build, so whichever starts first builds it
    context: .
    args: [PYTHON_IMAGE]  # passed on only when set in the environment; else the Dockerfile's base
  init: true            # tini as PID 1: forwards SIGTERM, reaps children
  stop_grace_period: 30s  # a server that has held many sessions can take more than 10 s to exit
  restart: unless-stopped

services:
  dashboard:
    <<: *image
    ports:
      - "${WISPSIM_HOST_PORT:-5006}:5006"
    environment:
      # The host:port users type in the browser. Never "*".
      WISPSIM_ALLOW_WEBSOCKET_ORIGIN: "${WISPSIM_ALLOW_WEBSOCKET_ORIGIN:-localhost:5006}"
      WISPSIM_NUM_THREADS: "${WISPSIM_NUM_THREADS:-0}"
      WISPSIM_CHECK_UNUSED_SESSIONS_MS: "${WISPSIM_CHECK_UNUSED_SESSIONS_MS:-5000}"
      WISPSIM_UNUSED_SESSION_LIFETIME_MS: "${WISPSIM_UNUSED_SESSION_LIFETIME_MS:-15000}"
      WISPSIM_LIBRARY: /data/wispsim-library.sqlite3
      # Empty: sweeps run in the dashboard's own process. Set to tcp://dask-scheduler:8786 with --profile sweeps.
      WISPSIM_DASK_SCHEDULER: "${WISPSIM_DASK_SCHEDULER:-}"
    volumes:
      - wispsim-library:/data

  dask-scheduler:
    <<: *image
    profiles: ["sweeps"]
    command: ["dask", "scheduler", "--port", "8786", "--dashboard-address", ":8787"]
    expose: ["8786", "8787"]
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8787/health', timeout=8)"]
      interval: 10s     # the workers wait for the first passing check
      timeout: 10s
      start_period: 30s
      retries: 3

  dask-worker:
    <<: *image
    profiles: ["sweeps"]
    command: ["dask", "worker", "tcp://dask-scheduler:8786", "--nworkers", "1", "--nthreads", "1",
              "--memory-limit", "4GiB", "--local-directory", "/tmp/dask-worker"]
    environment:
      WISPSIM_CACHE: /tmp/wispsim-cache
    depends_on:
      dask-scheduler:
        condition: service_healthy
    deploy:
      replicas: 2
    healthcheck:
      disable: true     # the image's check is the dashboard's; the scheduler watches its workers

volumes:
  wispsim-library:
