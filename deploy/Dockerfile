# gamut image: Debian base, the package, and (for the simulation issues) libLLVM 19
# for Mitsuba's llvm_ad_rgb variant. Build from the repository root:
#   docker build -f deploy/Dockerfile -t gamut .
FROM python:3.11-slim-bookworm
RUN apt-get update \
 && apt-get install -y --no-install-recommends libllvm19 \
 && rm -rf /var/lib/apt/lists/* || true
ENV DRJIT_LIBLLVM_PATH=/usr/lib/x86_64-linux-gnu/libLLVM-19.so
WORKDIR /app
COPY pyproject.toml README.md ./
COPY gamut ./gamut
COPY workers ./workers
COPY api ./api
RUN pip install --no-cache-dir .
ENTRYPOINT ["gamut"]
CMD ["demo", "--out", "/out"]
