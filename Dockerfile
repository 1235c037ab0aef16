# valverig: the service and its workers (one image; the command picks the role).
#   docker build -t valverig .          docker compose up -d --build (see docker-compose.yml)
# The package is installed editable from /app: frontend/ is found beside backend/ at run
# time, as in a checkout (the migrations are inside the package). The compose file's lab
# runs on PostgreSQL and may send campaigns to Dask: both extras.

# the frontend's one npm package (uPlot), from the committed lock file
FROM node:22-bookworm-slim AS frontend
WORKDIR /app/frontend
COPY frontend/package.json frontend/package-lock.json ./
RUN npm ci --no-audit --no-fund --loglevel=error --omit=dev

FROM python:3.11-slim-bookworm
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    NUMBA_CACHE_DIR=/var/cache/valverig/numba
# pg_dump and pg_restore (major version 15, as the compose file's postgres) for
# `valverig db backup`; can-utils to look at a real CAN interface (candump can0)
RUN apt-get update \
    && apt-get install -y --no-install-recommends postgresql-client can-utils \
    && rm -rf /var/lib/apt/lists/*
RUN useradd --create-home --uid 10001 --shell /usr/sbin/nologin valverig \
    && install -d -o valverig -g valverig /var/cache/valverig/numba /app/var /backups
WORKDIR /app
COPY pyproject.toml README.md alembic.ini ./
COPY backend ./backend
COPY frontend ./frontend
COPY --from=frontend /app/frontend/node_modules ./frontend/node_modules
RUN pip install -e '.[postgres,dask]' \
    && chown -R valverig:valverig /app/var
USER valverig
# default: SQLite in the container (the compose file sets PostgreSQL)
ENV VALVERIG_DATABASE_URL=sqlite:////app/var/valverig.db
EXPOSE 8000
ENTRYPOINT ["valverig"]
CMD ["serve", "--host", "0.0.0.0", "--port", "8000", "--no-worker"]
