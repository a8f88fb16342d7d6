# One image for every aamcm process of docker/compose.yaml (sim server, agent hosts, recorder, operator tools);
# the command picks the role. The zenoh router is the official eclipse/zenoh image. docs/deploy.md.
#   docker build -f docker/Dockerfile -t aamcm .        (from the repository root; .dockerignore keeps it small)
#
# Layers, slowest-changing first, so that a change of the source rebuilds only the last ones:
#   1. the CPU build of torch (from PyTorch's CPU index: no CUDA libraries), 2. the other dependencies,
#   read from pyproject.toml, 3. the source, installed without dependencies, 4. a non-root user.
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    MPLBACKEND=Agg

WORKDIR /opt/aamcm

# 1. torch, CPU only (the version of the project's `drl` extra)
ARG TORCH_VERSION=2.13.0
RUN pip install --index-url https://download.pytorch.org/whl/cpu "torch==${TORCH_VERSION}"

# 2. the dependencies of pyproject.toml (this layer changes only when pyproject.toml does)
COPY pyproject.toml README.md ./
RUN python -c "import tomllib; d = tomllib.load(open('pyproject.toml', 'rb'))['project']; \
print('\n'.join(d['dependencies']))" > /tmp/requirements.txt \
 && pip install -r /tmp/requirements.txt \
 && rm /tmp/requirements.txt

# 3. the source
COPY protocol ./protocol
COPY sim_server ./sim_server
COPY agent_client ./agent_client
COPY plugins ./plugins
RUN pip install --no-deps . && rm -rf /opt/aamcm/build

# 4. run as an unprivileged user; recordings and results go to the /recordings volume
RUN useradd --system --uid 10001 --user-group --create-home --home-dir /home/aamcm aamcm \
 && mkdir -p /recordings \
 && chown aamcm:aamcm /recordings
USER aamcm
WORKDIR /home/aamcm
VOLUME ["/recordings"]

ENTRYPOINT ["aamcm"]
CMD ["--help"]
