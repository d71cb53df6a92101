# The fleet on one host (the same shape spans machines): PostgreSQL, one API server with the
# dashboard (`serve --no-execute`), and two workers that execute the runs and jobs, all sharing the
# /data volume for checkpoints. Set FRAGFLOW_TOKEN and POSTGRES_PASSWORD (e.g. in docker/.env), then
#   docker compose -f docker/compose.yaml up --scale worker=2
# More workers: --scale worker=N (each takes --slots runs at a time). A worker that dies loses its
# leases after --lease-seconds; another continues its runs from their last checkpoint.
x-fragflow: &fragflow
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: fragflow
  environment:
    FRAGFLOW_DB: postgres://fragflow:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}@db:5432/fragflow
    FRAGFLOW_TOKEN: ${FRAGFLOW_TOKEN:?set FRAGFLOW_TOKEN}
  volumes:
    - fragflow-data:/data
  depends_on:
    db:
      condition: service_healthy
  restart: unless-stopped

services:
  db:
    image: postgres:15-bookworm
    environment:
      POSTGRES_USER: fragflow
      POSTGRES_DB: fragflow
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD}
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "fragflow", "-d", "fragflow"]
      interval: 2s
      retries: 30

  api:
    <<: *fragflow
    command: ["serve", "--no-execute", "--addr", "0.0.0.0:8080", "--data-dir", "/data"]
    ports:
      - "8080:8080"

  worker:
    <<: *fragflow
    command: ["worker", "--data-dir", "/data", "--slots", "1"]
    deploy:
      replicas: 2

volumes:
  fragflow-data:
  postgres-data:
