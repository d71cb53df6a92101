# One fragflow service: docker compose -f docker/compose.yaml up (set FRAGFLOW_TOKEN first).
services:
  fragflow:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    ports:
      - "8080:8080"
    environment:
      FRAGFLOW_TOKEN: ${FRAGFLOW_TOKEN:?set FRAGFLOW_TOKEN}
    volumes:
      - fragflow-data:/data
volumes:
  fragflow-data:
