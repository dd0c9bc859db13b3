# One image for the api and worker services (docker-compose.yml).
# Slim Python 3.11 with the CPU build of torch: pass the CPU wheel index of PyTorch as the build
# argument TORCH_INDEX_URL (without it pip resolves torch from the default index, which on Linux
# x86_64 is a multi-GB CUDA build).
FROM python:3.11-slim

ARG TORCH_INDEX_URL=""
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    EMPC_DATA_DIR=/data \
    EMPC_CACHE_DIR=/data/cache

# gcc compiles the NMPC solver once per problem (cached under EMPC_CACHE_DIR);
# git lets a run record the commit it ran with when the source is a checkout.
RUN apt-get update \
    && apt-get install -y --no-install-recommends gcc libc6-dev git \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
RUN if [ -n "$TORCH_INDEX_URL" ]; then \
        pip install --index-url "$TORCH_INDEX_URL" torch==2.13.0; \
    else \
        pip install torch==2.13.0; \
    fi
COPY pyproject.toml README.md ./
COPY backend ./backend
COPY db ./db
COPY worker ./worker
COPY frontend ./frontend
# The published results (6 MB), which "Load the published results" restores (EMPC_PUBLISHED_RESULTS_DIR).
COPY docs/results ./docs/results
RUN pip install -e . && useradd --create-home --uid 1000 empc && mkdir -p /data && chown empc /data
USER empc
VOLUME ["/data"]
EXPOSE 8000
CMD ["empc", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "0"]
