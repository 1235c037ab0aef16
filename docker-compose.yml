# valverig lab deployment: PostgreSQL, the service, one control worker per rig, a compute
# worker. Configuration comes from the environment (an `.env` file beside this one):
#
#   POSTGRES_PASSWORD=...            the database password (required)
#   VALVERIG_SECRET_KEY=...          signs sessions and tokens (required: the service binds 0.0.0.0)
#   VALVERIG_ADMIN_PASSWORD=...      password of the first user `admin` (required)
#   VALVERIG_PORT=8000               the port the service is published on (optional)
#
#   docker compose up -d --build     then http://localhost:8000/ (API at /api/v1, docs at /docs)
#
# The schema is migrated once, from one place: the one-shot `migrate` service runs
# `valverig db upgrade` and everything else waits for it to complete successfully. Workers
# refuse a database whose schema revision they do not know. See docs/deployment.md.

x-valverig-env: &valverig-env
  VALVERIG_DATABASE_URL: postgresql+psycopg://valverig:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}@postgres:5432/valverig
  VALVERIG_SECRET_KEY: ${VALVERIG_SECRET_KEY:?set VALVERIG_SECRET_KEY}
  VALVERIG_ADMIN_PASSWORD: ${VALVERIG_ADMIN_PASSWORD:?set VALVERIG_ADMIN_PASSWORD}
  VALVERIG_CONTROL_RATE_HZ: ${VALVERIG_CONTROL_RATE_HZ:-500}
  VALVERIG_CORS_ORIGINS: ${VALVERIG_CORS_ORIGINS:-}

x-valverig: &valverig
  image: valverig:latest
  build:
    context: .
    dockerfile: Dockerfile
  environment: *valverig-env
  init: true
  stop_grace_period: 30s
  logging:
    driver: json-file
    options:
      max-size: 10m
      max-file: "5"

services:
  postgres:
    image: postgres:15-bookworm  # the major version of the image's pg_dump (db backup)
    environment:
      POSTGRES_DB: valverig
      POSTGRES_USER: valverig
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U valverig -d valverig -q"]
      interval: 5s
      timeout: 5s
      retries: 12
      start_period: 10s
    restart: unless-stopped

  # one-shot: Alembic upgrade to head, before anything else touches the database
  migrate:
    <<: *valverig
    command: ["db", "upgrade"]
    depends_on:
      postgres:
        condition: service_healthy
    restart: "no"

  service:
    <<: *valverig
    # --no-worker: the rig workers below are containers of their own
    command: ["serve", "--host", "0.0.0.0", "--port", "8000", "--no-worker"]
    ports:
      - "${VALVERIG_PORT:-8000}:8000"
    depends_on:
      postgres:
        condition: service_healthy
      migrate:
        condition: service_completed_successfully
    healthcheck:
      # GET /api/v1/health answers 200 only with the database up and the schema at head
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health', timeout=4)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 60s
    restart: unless-stopped

  # a control worker per rig, here on simulated rigs in real time; for a real rig see
  # docs/deployment.md (--interface socketcan --channel can0 --bitrate 1000000, network_mode: host).
  # sim-1 is seeded; sim-2 is registered by an admin (PUT /api/v1/rigs/sim-2): until then its
  # worker exits with "rig 'sim-2' is not registered" and is restarted.
  worker-sim-1:
    <<: *valverig
    command: ["worker", "--rig", "sim-1", "--simulated", "--realtime"]
    depends_on:
      migrate:
        condition: service_completed_successfully
      service:
        condition: service_healthy
    restart: unless-stopped

  worker-sim-2:
    <<: *valverig
    command: ["worker", "--rig", "sim-2", "--simulated", "--realtime"]
    depends_on:
      migrate:
        condition: service_completed_successfully
      service:
        condition: service_healthy
    restart: unless-stopped

  # The compute worker for robustness campaigns: bound to no rig, it claims campaign chunks
  # from the database under leases (scale it: `docker compose up --scale worker-campaigns=3`).
  # With VALVERIG_DASK_SCHEDULER=tcp://host:8786 it submits the chunks to that Dask cluster
  # instead of computing them itself.
  worker-campaigns:
    <<: *valverig
    command: ["worker", "--campaigns"]
    environment:
      <<: *valverig-env
      VALVERIG_DASK_SCHEDULER: ${VALVERIG_DASK_SCHEDULER:-}
    depends_on:
      migrate:
        condition: service_completed_successfully
      service:
        condition: service_healthy
    restart: unless-stopped

volumes:
  pgdata:
