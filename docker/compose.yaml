# wetdem on one Docker host: PostgreSQL, the API service and N workers (docker/README.md).
#
#   WETDEM_API_TOKEN=$(openssl rand -hex 24) WETDEM_WORKER_TOKEN=$(openssl rand -hex 24) \
#     docker compose -f docker/compose.yaml up -d --scale worker=4
#
# Variables (from the shell or an .env file next to this file):
#   WETDEM_API_TOKEN           required; every request but /healthz needs it
#   WETDEM_WORKER_TOKEN        required; the workers' token, for the /v1/worker/ routes
#                              only (it must differ from the API token)
#   POSTGRES_PASSWORD          default "wetdem"; set your own before exposing PostgreSQL
#                              (URL-safe characters only: it is pasted into the URL)
#   WETDEM_WORKERS             worker containers (default 2; `--scale worker=N` overrides)
#   WETDEM_WORKER_CONCURRENCY  jobs per worker container (default 2)
#
# Workers speak only HTTP to the API (claim, heartbeat, checkpoint upload and download,
# the results file streamed with its SHA-256): they get WETDEM_URL and the worker token,
# no database URL and no shared volume. The data directory (/data: results/,
# checkpoints/, plots/) belongs to the API alone; a worker's own files (the jobs it runs
# now) stay in its container. Workers on other hosts (or on Slurm: `wetdem slurm submit`)
# need the same two variables, with WETDEM_URL naming this API through a TLS proxy.

x-wetdem: &wetdem
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: wetdem:latest
  init: true
  restart: unless-stopped

services:
  postgres:
    image: postgres:16
    restart: unless-stopped
    environment:
      POSTGRES_USER: wetdem
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-wetdem}
      POSTGRES_DB: wetdem
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U wetdem -d wetdem"]
      interval: 5s
      timeout: 5s
      retries: 10
    # only the API connects to it; workers, here or elsewhere, reach the API over HTTP

  api:
    <<: *wetdem
    environment:
      WETDEM_DATABASE_URL: postgresql+psycopg://wetdem:${POSTGRES_PASSWORD:-wetdem}@postgres:5432/wetdem
      WETDEM_API_TOKEN: ${WETDEM_API_TOKEN:?set WETDEM_API_TOKEN}
      WETDEM_WORKER_TOKEN: ${WETDEM_WORKER_TOKEN:?set WETDEM_WORKER_TOKEN}
      WETDEM_DATA_DIR: /data
    volumes:
      - results:/data   # the API's alone: results, checkpoints, plots
    command: ["serve", "--host", "0.0.0.0", "--port", "8000"]
    ports:
      - "127.0.0.1:8000:8000"   # this host only; put a TLS proxy in front to go further
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4)"]
      interval: 5s
      timeout: 5s
      retries: 5
      start_period: 60s

  worker:
    <<: *wetdem
    environment:
      WETDEM_URL: http://api:8000
      WETDEM_WORKER_TOKEN: ${WETDEM_WORKER_TOKEN:?set WETDEM_WORKER_TOKEN}
      WETDEM_DATA_DIR: /tmp/wetdem-worker   # its own files, in the container
    command: ["worker", "--concurrency", "${WETDEM_WORKER_CONCURRENCY:-2}"]
    # a worker that starts first retries with backoff; waiting for a healthy API only
    # spares its log
    depends_on:
      api:
        condition: service_healthy
    # SIGTERM makes a worker release its jobs (resumed elsewhere from their checkpoints)
    stop_grace_period: 30s
    healthcheck:
      disable: true
    deploy:
      replicas: ${WETDEM_WORKERS:-2}

volumes:
  pgdata:
  results:
