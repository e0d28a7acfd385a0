# The gamut image: one image for the Dask scheduler, the workers, the API and the
# sweep driver (DESIGN section 2). The scheduler needs the package too: it
# deserialises the task graphs the driver submits.
#
#   docker build -f deploy/Dockerfile -t gamut .      (from the repository root)
#
# Classic-builder syntax only (no RUN --mount): docker-compose 1.29 builds
# through docker-py without BuildKit.

# Debian 12 (bookworm). Mitsuba's llvm_ad_rgb variant needs libLLVM >= 16
# (bookworm's default 14 and 15 crash it); libllvm19 1:19.1.7-3~deb12u1 is in
# bookworm's own main archive (a stable update, `apt-cache policy libllvm19`),
# so neither bookworm-backports nor a trixie base is needed. The library path
# below is the amd64 one: this is a linux/amd64 image.
FROM python:3.11-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so

RUN apt-get update \
 && apt-get install -y --no-install-recommends libllvm19 \
 && rm -rf /var/lib/apt/lists/* \
 && test -e "$DRJIT_LIBLLVM_PATH"

RUN groupadd --gid 10001 gamut \
 && useradd --create-home --uid 10001 --gid 10001 --shell /usr/sbin/nologin gamut \
 && install -d -o 10001 -g 10001 /var/lib/gamut/recipes
# /var/lib/gamut/recipes: the API workers' shared recipes folder (a named volume in
# docker-compose.yml takes this ownership when it is first created)

WORKDIR /opt/gamut

# The dependencies in a layer of their own, rebuilt only when pyproject.toml (or
# README.md, which it reads) changes: empty stand-ins for the three packages let
# pip resolve the extras without the sources, then the stand-in is removed.
COPY pyproject.toml README.md ./
RUN mkdir gamut workers api \
 && touch gamut/__init__.py workers/__init__.py api/__init__.py \
 && pip install '.[workers,server,s3]' \
 && pip uninstall -y gamut \
 && rm -rf gamut workers api build ./*.egg-info

# The package itself; a source change rebuilds only this layer.
COPY gamut ./gamut
COPY workers ./workers
COPY api ./api
RUN pip install '.[workers,server,s3]' \
 && rm -rf build ./*.egg-info \
 && pip check

# scheduler, scheduler dashboard and /health, worker dashboard and /health, API
EXPOSE 8786 8787 8789 8000

# A numeric user, so that Kubernetes' runAsNonRoot can verify it. Dr.Jit keeps its
# kernel cache under $HOME, so the user has a writable home; the working directory
# is not the source tree, so nothing shadows the installed package.
USER 10001:10001
WORKDIR /home/gamut
CMD ["gamut", "--help"]
