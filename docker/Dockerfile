# syntax=docker/dockerfile:1
# cmpdb service image: `cmpdb serve` by default; compose.yaml also runs `cmpdb worker` and
# `cmpdb viewer` from it. Build from the repository root (the context):
#   docker build -f docker/Dockerfile -t cmpdb:latest .
# Beyond loopback the API wants a key: docker run -e CMPDB_ADMIN_KEY=... -p 8000:8000 cmpdb
# The iiwa14 model is downloaded by the locked mujoco-menagerie package (checksummed against
# its registry). Without access to its release assets, give a local copy laid out as under
# MENAGERIE_ROOT instead; a named context replaces the stage of the same name:
#   docker build -f docker/Dockerfile --build-context menagerie=../shared/menagerie -t cmpdb:latest .
# A base image digest may be pinned too: --build-arg PYTHON_IMAGE=python:3.11-slim-bookworm@sha256:...
ARG PYTHON_IMAGE=python:3.11-slim-bookworm

FROM ${PYTHON_IMAGE} AS base
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

# The locked runtime dependencies alone: this layer survives edits of the source.
# constraints.txt also pins the dev tools; only the base and these extras of pyproject are
# installed: the service, team mode (PostgreSQL, `cmpdb worker`) and the live view.
FROM base AS deps
ARG CMPDB_EXTRAS=server,team,viewer
RUN python -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH
WORKDIR /src
COPY constraints.txt pyproject.toml ./
RUN python -c "import sys, tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; print(*p['dependencies'], *(r for x in sys.argv[1].split(',') for r in p['optional-dependencies'][x]), sep='\n')" "$CMPDB_EXTRAS" > runtime.txt \
    && pip install -r runtime.txt -c constraints.txt

FROM deps AS build
COPY README.md LICENSE ./
COPY cmpdb ./cmpdb
COPY server ./server
COPY db ./db
COPY web_viewer ./web_viewer
RUN pip install --no-deps . && pip check

# Only the models the service uses, each with its LICENSE; the build fails without it.
FROM deps AS menagerie-download
RUN model="$(MENAGERIE_CACHE_DIR=/tmp/menagerie python -m mujoco_menagerie path kuka_iiwa_14)" \
    && mkdir /out && cp -r "$model" /out/kuka_iiwa_14 \
    && rm -f /out/kuka_iiwa_14/.complete \
    && test -f /out/kuka_iiwa_14/LICENSE

FROM scratch AS menagerie
COPY --from=menagerie-download /out/ /

FROM base AS runtime
RUN useradd --system --uid 10001 --user-group --create-home --home-dir /home/cmpdb cmpdb
COPY --from=build /opt/venv /opt/venv
COPY --from=menagerie /kuka_iiwa_14 /opt/menagerie/kuka_iiwa_14
ENV PATH=/opt/venv/bin:$PATH \
    MENAGERIE_ROOT=/opt/menagerie
# Numeric, so that an orchestrator can verify it is not root (Kubernetes' runAsNonRoot).
USER 10001:10001
# An SQLite database (the default CMPDB_DATABASE_URL) would go to ./var/ here.
WORKDIR /home/cmpdb

# 8000: REST API; 8080: the live 3D view (`cmpdb viewer`, or serve's own child process).
EXPOSE 8000 8080
# Liveness of `cmpdb serve`; compose.yaml gives the viewer its own check and the workers none.
HEALTHCHECK --interval=10s --timeout=5s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import os, urllib.request as u; u.urlopen('http://127.0.0.1:%s/api/v1/health' % os.environ.get('CMPDB_PORT', '8000'), timeout=4)"]
CMD ["cmpdb", "serve", "--host", "0.0.0.0"]
