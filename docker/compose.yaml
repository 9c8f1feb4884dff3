# Team mode: one PostgreSQL, the API (which defers jobs to the queue) and two workers.
#   docker compose -f docker/compose.yaml up --build
# API on http://localhost:8000/api/v1, live view on http://localhost:8080.
# More workers, on this machine or others pointed at the same database:
#   docker compose -f docker/compose.yaml up --scale worker=4
name: cmpdb

x-cmpdb: &cmpdb
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: cmpdb:latest
  environment:
    CMPDB_DATABASE_URL: postgresql+psycopg://cmpdb:cmpdb@postgres:5432/cmpdb
    CMPDB_JOB_RUNNER: procrastinate
  depends_on:
    postgres:
      condition: service_healthy
  restart: unless-stopped

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: cmpdb
      POSTGRES_PASSWORD: cmpdb
      POSTGRES_DB: cmpdb
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U cmpdb -d cmpdb"]
      interval: 2s
      timeout: 5s
      retries: 30

  api:
    <<: *cmpdb
    command: ["cmpdb", "serve", "--host", "0.0.0.0"]
    ports:
      - "8000:8000"
      - "8080:8080"
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health')"
      interval: 5s
      timeout: 5s
      retries: 12

  worker:
    <<: *cmpdb
    # Schema upgrades are serialized by an advisory lock, so workers and the API may start
    # together; each worker runs one job at a time.
    command: ["cmpdb", "worker", "--concurrency", "1"]
    deploy:
      replicas: 2

volumes:
  pgdata:
