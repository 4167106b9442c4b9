# wetdem on one Docker host: PostgreSQL, the API service and N workers (docker/README.md).
#
#   WETDEM_API_TOKEN=$(openssl rand -hex 24) \
#     docker compose -f docker/compose.yaml up -d --scale worker=4
#
# Variables (from the shell or an .env file next to this file):
#   WETDEM_API_TOKEN           required; every request but /healthz needs it
#   POSTGRES_PASSWORD          default "wetdem"; set your own before exposing PostgreSQL
#                              (URL-safe characters only: it is pasted into the URL)
#   WETDEM_WORKERS             worker containers (default 2; `--scale worker=N` overrides)
#   WETDEM_WORKER_CONCURRENCY  jobs per worker container (default 2)
#
# The data directory (/data: results/, checkpoints/, plots/) is shared by the API and every
# worker: workers write results/<job>.h5 and checkpoints/<job>.ckpt, the API serves and
# deletes them, and a job released by one worker is resumed by another from its checkpoint.
# The database stores each result by its absolute path (/data/results/<job>.h5), so every
# container and every worker on another host must see this directory at the same path.
# Here the named volume `results` does that for the containers of this one host; for
# workers on several hosts put the data directory on shared storage (NFS or similar, see
# the `results` volume below and docker/README.md).

x-wetdem: &wetdem
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: wetdem:latest
  init: true
  restart: unless-stopped
  environment:
    WETDEM_DATABASE_URL: postgresql+psycopg://wetdem:${POSTGRES_PASSWORD:-wetdem}@postgres:5432/wetdem
    WETDEM_API_TOKEN: ${WETDEM_API_TOKEN:?set WETDEM_API_TOKEN}
    WETDEM_DATA_DIR: /data
  volumes:
    - results:/data   # shared by api and worker (and workers elsewhere: same path)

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
    # Workers on other hosts connect to PostgreSQL directly: publish it to them (and set
    # POSTGRES_PASSWORD), e.g.
    # ports:
    #   - "5432:5432"

  api:
    <<: *wetdem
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
    command: ["worker", "--concurrency", "${WETDEM_WORKER_CONCURRENCY:-2}"]
    # the API migrates the schema when it starts (healthy = migrated): workers wait for it
    # rather than racing it to create the tables on an empty database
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
  # For workers on several hosts, the results volume must be shared storage, e.g. NFS
  # (the same export mounted at /data by every worker, here and on the other hosts):
  #   results:
  #     driver: local
  #     driver_opts:
  #       type: nfs
  #       o: "addr=nfs.example.org,rw,nfsvers=4.1"
  #       device: ":/export/wetdem"
