# Scale-out deployment: PostgreSQL, the API (no embedded workers) and N workers sharing one
# artifact volume.  docker compose up --scale worker=4
# Settings reach every process through EMPC_* variables (db/settings.py).
x-empc-environment: &empc-environment
  EMPC_DATABASE_URL: postgresql+psycopg://empc:${EMPC_DB_PASSWORD:-empc}@db:5432/empc
  EMPC_DATA_DIR: /data
  EMPC_CACHE_DIR: /data/cache
  EMPC_API_TOKEN: ${EMPC_API_TOKEN:-}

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

volumes:
  pgdata:
  artifacts:
