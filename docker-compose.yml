# Scale-out deployment: PostgreSQL, the API (no embedded workers) and N workers sharing one
# artifact volume.  docker compose up --scale worker=4
# On Ray instead (profile "ray"): a Ray head, N Ray worker nodes and one dispatcher that runs
# each queued run as a Ray task (docs/deploy.md).
#   docker compose --profile ray up --scale worker=0 --scale ray-worker=4
# Settings reach every process through EMPC_* variables (db/settings.py, backend/settings.py).
x-empc-environment: &empc-environment
  EMPC_DATABASE_URL: postgresql+psycopg://empc:${EMPC_DB_PASSWORD:-empc}@db:5432/empc
  EMPC_DATA_DIR: /data
  EMPC_CACHE_DIR: /data/cache
  EMPC_API_TOKEN: ${EMPC_API_TOKEN:-}
  # The API answers only the Host names it knows (DNS rebinding): the published port is reached
  # as 127.0.0.1 / localhost (always served), other containers reach it by its service name
  # (http://api:8000); add a proxy's or LAN name with EMPC_ALLOWED_HOSTS=name1,name2.
  EMPC_ALLOWED_HOSTS: api,${EMPC_ALLOWED_HOSTS:-}

services:
  db:
    image: postgres:15
    environment:
      POSTGRES_USER: empc
      POSTGRES_PASSWORD: ${EMPC_DB_PASSWORD:-empc}
      POSTGRES_DB: empc
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U empc -d empc"]
      interval: 5s
      timeout: 5s
      retries: 12
    restart: unless-stopped

  api:
    build: .
    image: empc-dashboard:latest
    command: ["empc", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "0"]
    environment:
      <<: *empc-environment
    volumes:
      - artifacts:/data
    ports:
      - "127.0.0.1:8000:8000"
    depends_on:
      db:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 6
    restart: unless-stopped

  worker:
    build: .
    image: empc-dashboard:latest
    command: ["empc", "worker", "--concurrency", "1"]
    environment:
      <<: *empc-environment
    volumes:
      - artifacts:/data
    depends_on:
      db:
        condition: service_healthy
      api:
        condition: service_healthy
    stop_grace_period: 60s
    restart: unless-stopped

  # --- profile "ray" -------------------------------------------------------------------------
  # The head schedules and holds no CPUs for runs; every ray-worker offers EMPC_RAY_NODE_CPUS.
  # All Ray nodes and the dispatcher run the same image: Ray needs one version on every node.
  ray-head:
    profiles: ["ray"]
    build: .
    image: empc-dashboard:latest
    command: ["ray", "start", "--head", "--block", "--port", "6379", "--num-cpus", "0", "--include-dashboard", "false", "--disable-usage-stats"]
    environment:
      <<: *empc-environment
    volumes:
      - artifacts:/data
    shm_size: 2gb
    healthcheck:
      test: ["CMD", "ray", "health-check", "--address", "ray-head:6379"]
      interval: 5s
      timeout: 10s
      retries: 12
    restart: unless-stopped

  ray-worker:
    profiles: ["ray"]
    build: .
    image: empc-dashboard:latest
    command: ["ray", "start", "--address", "ray-head:6379", "--block", "--num-cpus", "${EMPC_RAY_NODE_CPUS:-2}", "--disable-usage-stats"]
    environment:
      <<: *empc-environment
    volumes:
      - artifacts:/data
    shm_size: 2gb
    depends_on:
      ray-head:
        condition: service_healthy
    restart: unless-stopped

  ray-dispatcher:
    profiles: ["ray"]
    build: .
    image: empc-dashboard:latest
    command: ["empc", "worker", "--executor", "ray", "--ray-address", "ray-head:6379", "--cpus-per-run", "1"]
    environment:
      <<: *empc-environment
    volumes:
      - artifacts:/data
    depends_on:
      db:
        condition: service_healthy
      api:
        condition: service_healthy
      ray-head:
        condition: service_healthy
    stop_grace_period: 60s
    restart: unless-stopped

volumes:
  pgdata:
  artifacts:
