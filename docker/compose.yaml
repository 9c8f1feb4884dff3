# Team mode (docs/deployment.md, "Team deployment"): PostgreSQL, the API, procrastinate workers
# and the live 3D view, all from the image of docker/Dockerfile.
#   export CMPDB_ADMIN_KEY=... POSTGRES_PASSWORD=...
#   docker compose -f docker/compose.yaml up -d --build --scale worker=4
# Only the API is published (http://localhost:8000/api/v1); it serves the live view,
# key-checked, at /viewer/. tests/deploy checks every name here against Settings and the CLI.
name: cmpdb

x-cmpdb-env: &cmpdb-env
  # URL-safe password (letters, digits, - and _): it is part of this URL.
  CMPDB_DATABASE_URL: postgresql+psycopg://cmpdb:${POSTGRES_PASSWORD:-cmpdb}@postgres:5432/cmpdb
  CMPDB_JOB_RUNNER: procrastinate
  CMPDB_LOG_LEVEL: ${CMPDB_LOG_LEVEL:-INFO}
  CMPDB_LOG_JSON: "true"

x-cmpdb: &cmpdb
  image: ${CMPDB_IMAGE:-cmpdb:latest}
  build:
    context: ..
    dockerfile: docker/Dockerfile
  environment: *cmpdb-env
  depends_on:
    postgres:
      condition: service_healthy
  restart: unless-stopped

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: cmpdb
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-cmpdb}
      POSTGRES_DB: cmpdb
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U cmpdb -d cmpdb"]
      interval: 2s
      timeout: 5s
      retries: 30
    restart: unless-stopped

  api:
    <<: *cmpdb
    # serve upgrades the schema at start (an advisory lock serializes it with the workers').
    command: ["cmpdb", "serve", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      <<: *cmpdb-env
      # On a non-loopback host the API refuses to start without a key: this one is stored
      # (its argon2 hash) as the admin key "bootstrap-<8 hex digits>".
      CMPDB_ADMIN_KEY_FILE: /run/secrets/cmpdb_admin_key
      # The live view runs in its own container; the API proxies /viewer/ to it.
      CMPDB_VIEWER_UPSTREAM: http://viewer:8080
    secrets:
      - cmpdb_admin_key
    ports:
      - "${API_PORT:-8000}:8000"
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - "import urllib.request as u; u.urlopen('http://127.0.0.1:8000/api/v1/health', timeout=4)"
      interval: 5s
      timeout: 5s
      retries: 12
      start_period: 60s

  worker:
    <<: *cmpdb
    # One job at a time per container; scale with `--scale worker=N`. Workers also bring the
    # schema to head at start, so they need not wait for the API.
    command: ["cmpdb", "worker", "--concurrency", "1"]
    environment:
      <<: *cmpdb-env
      # Learning runs below the API's priority on shared cores (10 is the default; 0: equal):
      # 3 jobs beside the API cost 30 clients little latency (docs/benchmarks.md).
      CMPDB_JOB_NICE: "10"
    deploy:
      replicas: 2
    # No HTTP port: a worker's liveness is its heartbeat, which the API's /api/v1/ready checks.
    healthcheck:
      disable: true

  viewer:
    <<: *cmpdb
    # Reads the jobs tables, so it starts once the API has migrated them. Not published: only
    # the API reaches it, behind its key check.
    command: ["cmpdb", "viewer", "--host", "0.0.0.0", "--port", "8080"]
    expose:
      - "8080"
    depends_on:
      api:
        condition: service_healthy
    healthcheck:
      test:
        - CMD
        - python
        - -c
        - "import urllib.request as u; u.urlopen('http://127.0.0.1:8080/', timeout=4)"
      interval: 5s
      timeout: 5s
      retries: 12

secrets:
  # From the environment of `docker compose`; for a file instead: `file: ./cmpdb_admin_key`.
  cmpdb_admin_key:
    environment: CMPDB_ADMIN_KEY

volumes:
  pgdata:
