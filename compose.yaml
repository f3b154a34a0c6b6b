# Fetchwise with PostgreSQL and Redis: `docker compose up --build` (README.md,
# "Docker"; docs/deploy.md).  Secrets come from the environment or a .env
# file beside this file (never committed: .gitignore has .env), e.g.
#   FETCHWISE_DB_PASSWORD=$(openssl rand -hex 24)     # URL-safe: it goes into a URL
#   FETCHWISE_SECRET_KEY=$(openssl rand -hex 32)      # signs the pages' cookies
#   FETCHWISE_ADMIN_PASSWORD=...                      # optional: `admin bootstrap` only
# `migrate` upgrades the database and exits; `app` and `worker` start after it.
# More workers: `docker compose up -d --scale worker=3` (or
# FETCHWISE_WORKER_REPLICAS=3); keep workers x FETCHWISE_WORKERS (each review's
# re-solve pool) at or under the machine's cores.

x-fetchwise: &fetchwise
  image: fetchwise:0.1.0
  build: .
  restart: unless-stopped
  environment: &fetchwise-env
    FETCHWISE_DATABASE_URL: postgresql+psycopg://fetchwise:${FETCHWISE_DB_PASSWORD:?set FETCHWISE_DB_PASSWORD (in .env)}@db:5432/fetchwise
    FETCHWISE_QUEUE_URL: redis://redis:6379/0
    FETCHWISE_SECRET_KEY: ${FETCHWISE_SECRET_KEY:?set FETCHWISE_SECRET_KEY (in .env)}

services:
  db:
    image: postgres:15
    restart: unless-stopped
    environment:
      POSTGRES_USER: fetchwise
      POSTGRES_DB: fetchwise
      POSTGRES_PASSWORD: ${FETCHWISE_DB_PASSWORD:?set FETCHWISE_DB_PASSWORD (in .env)}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U fetchwise -d fetchwise"]
      interval: 5s
      timeout: 5s
      retries: 10

  redis:
    # the queue only: a job lost with it is put back by the reaper from the
    # job table in PostgreSQL
    image: redis:7
    restart: unless-stopped
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 5s
      retries: 10

  migrate:
    <<: *fetchwise
    command: ["db", "upgrade"]
    restart: "no"
    healthcheck:
      disable: true
    depends_on:
      db:
        condition: service_healthy

  app:
    <<: *fetchwise
    command: ["serve"]
    environment:
      <<: *fetchwise-env
      # read by `docker compose run --rm app admin bootstrap` (a trial:
      # the first admin, two tokens and the case study); empty: generated
      FETCHWISE_ADMIN_PASSWORD: ${FETCHWISE_ADMIN_PASSWORD:-}
    ports:
      - "8000:8000"
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy

  worker:
    <<: *fetchwise
    command: ["worker", "--processes", "1"]
    # SIGTERM puts a running job back in the queue; give it time to
    stop_grace_period: 30s
    healthcheck:
      disable: true   # the image's check asks /healthz: a worker serves no HTTP
    deploy:
      replicas: ${FETCHWISE_WORKER_REPLICAS:-1}
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy

volumes:
  pgdata:
