# cmpdb service image: `cmpdb serve` by default, `cmpdb worker` in team mode (compose.yaml).
# Build from the repository root: docker build -f docker/Dockerfile -t cmpdb .
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /src
# Only what the distribution needs (see pyproject's packages and package data).
COPY pyproject.toml README.md ./
COPY server ./server
COPY db ./db
COPY web_viewer ./web_viewer
RUN pip install . && rm -rf /src/build

RUN useradd --create-home cmpdb
USER cmpdb
WORKDIR /home/cmpdb

# 8000: REST API, 8080: the live 3D view (viser runs its own server).
EXPOSE 8000 8080
CMD ["cmpdb", "serve", "--host", "0.0.0.0"]
