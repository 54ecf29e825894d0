# Distributed deployment: PostgreSQL + Redis + API (with viewer) + N workers.
#   HULLSCAN_USERS='[...]' HULLSCAN_SESSION_SECRET=... docker compose up --build --scale worker=3
# Users come from `hullscan users add NAME --role operator|reviewer` (docs/security.md); the
# API refuses to listen on 0.0.0.0 without them. The 3D page is served by the API at
# /viewer/ (its own viser port stays inside the container). Put TLS in front (docs/security.md).
name: hullscan

x-hullscan-env: &hullscan-env
  HULLSCAN_DATABASE_URL: postgresql+psycopg://hullscan:hullscan@postgres:5432/hullscan
  HULLSCAN_BROKER_URL: redis://redis:6379/0
  HULLSCAN_JOB_BACKEND: dramatiq
  HULLSCAN_DATA_DIR: /data
  HULLSCAN_ARTIFACT_DIR: /data/artifacts
  HULLSCAN_USERS: ${HULLSCAN_USERS:?set HULLSCAN_USERS (hullscan users add NAME --role operator)}
  HULLSCAN_SESSION_SECRET: ${HULLSCAN_SESSION_SECRET:?set HULLSCAN_SESSION_SECRET to a long random string}
  MUJOCO_GL: egl

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: hullscan
      POSTGRES_PASSWORD: hullscan
      POSTGRES_DB: hullscan
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "hullscan", "-d", "hullscan"]
      interval: 5s
      timeout: 3s
      retries: 20

  redis:
    image: redis:7
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redisdata:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 20

  migrate:
    build: .
    environment: *hullscan-env
    command: ["hullscan", "db", "upgrade"]
    depends_on:
      postgres:
        condition: service_healthy

  api:
    build: .
    environment: *hullscan-env
    command: ["hullscan", "run", "--host", "0.0.0.0", "--port", "8000", "--viewer-port", "8080"]
    ports:
      - "8000:8000"
    volumes:
      - artifacts:/data
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz')"]
      interval: 10s
      timeout: 5s
      retries: 10

  worker:
    build: .
    environment: *hullscan-env
    command: ["hullscan", "worker", "--processes", "2"]
    volumes:
      - artifacts:/data
    depends_on:
      migrate:
        condition: service_completed_successfully
      redis:
        condition: service_healthy
    deploy:
      replicas: 2

volumes:
  pgdata:
  redisdata:
  artifacts:
