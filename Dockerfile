# biaxdem service: the run queue, the REST API and the page on port 8000.
#
#   docker build -t biaxdem .
#   docker run -p 8000:8000 -e BIAXDEM_TOKEN=change-me -v biaxdem-data:/data biaxdem
#
# Bound to 0.0.0.0 inside the container, so writes need the token: the server
# refuses to start without BIAXDEM_TOKEN.  Install steps as in .ci/run: a
# virtual environment and `pip install .` (build-essential for the Cython kernel).
FROM python:3.11-slim

ENV DEBIAN_FRONTEND=noninteractive \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

RUN apt-get update \
    && apt-get install -y --no-install-recommends tini build-essential \
    && rm -rf /var/lib/apt/lists/*

# The kernel is compiled for the build machine's CPU (-march=native, as in
# .ci/run).  For an image that must run on other CPUs:
#   docker build --build-arg BIAXDEM_MARCH=x86-64-v2 -t biaxdem .
ARG BIAXDEM_MARCH=native

WORKDIR /src
COPY pyproject.toml setup.py README.md ./
COPY solver/ solver/
COPY service/ service/
COPY static/ static/
# build the kernel from its source here, never from a host's compiled leftovers
RUN find solver -name '*.so' -delete \
    && python3 -m venv /opt/venv \
    && /opt/venv/bin/python -m pip install --upgrade pip \
    && BIAXDEM_MARCH="$BIAXDEM_MARCH" /opt/venv/bin/pip install . \
    && rm -rf build

ENV PATH=/opt/venv/bin:$PATH \
    BIAXDEM_DATA_DIR=/data

RUN useradd --create-home --uid 1000 biaxdem \
    && mkdir -p /data \
    && chown biaxdem:biaxdem /data
USER biaxdem
WORKDIR /home/biaxdem
VOLUME ["/data"]
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=5s --start-period=20s \
    CMD python -c "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/livez', timeout=4)"

# tini is PID 1: it forwards signals to the server and reaps every orphan
# (the dispatcher also reaps the ensemble workers it orphans, for servers that
# run as PID 1 or as a subreaper without an init)
ENTRYPOINT ["/usr/bin/tini", "--"]
# BIAXDEM_TOKEN comes from `docker run -e` (never baked into the image)
CMD ["biaxdem", "serve", "--host", "0.0.0.0", "--port", "8000"]
