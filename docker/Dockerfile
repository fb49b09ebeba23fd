# One image, three roles (server, controller, simulator + its CAN hub): the same code and
# dependencies everywhere; the compose file picks the command. Build from the repository root:
#   docker build -f docker/Dockerfile -t jumbo-console .
# BASE is any Debian 12 with python3 (3.11) and python3-venv: the official image by default;
# `make test-deploy` builds one with mmdebstrap where no registry is reachable (docker/deploy.py).
ARG BASE=python:3.11-slim-bookworm
FROM ${BASE} AS base
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PATH=/opt/venv/bin:$PATH
WORKDIR /app
COPY pyproject.toml README.md ./
COPY controller ./controller
COPY server ./server
COPY sim ./sim
COPY jumbo ./jumbo
COPY web ./web
COPY plans ./plans
RUN python3 -m venv /opt/venv \
    && pip install --no-compile -e . \
    && useradd --system --uid 10001 --home /data jumbo \
    && mkdir -p /data && chown jumbo /data
USER 10001
VOLUME ["/data"]

FROM base AS server
ENV JUMBO_DATA_DIR=/data JUMBO_HOST=0.0.0.0 JUMBO_PORT=8000
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=3s CMD ["python3", "-c", "import urllib.request as u; u.urlopen('http://127.0.0.1:8000/', timeout=2)"]
CMD ["jumbo", "serve"]

FROM base AS controller
# The controller refuses to start without its rig's command key and Zenoh identity (no --insecure
# here): mount them at these paths (`jumbo secrets`; docker/compose.yaml gives the full command).
CMD ["jumbo", "controller", "--journal", "/data/controller.journal", "--command-key", "/secrets/rig-r1.key", "--zenoh-mode", "client", "--zenoh-credentials", "/secrets/zenoh/rig-r1.cred"]

FROM base AS sim
CMD ["jumbo", "sim", "plans/traelen.json"]
