# The packing service with PostgreSQL. From the repository root:
#   PACKING_API_KEYS="key1:tenant-a,key2:tenant-b" docker compose -f docker/compose.yaml up --build
# The service refuses to start without PACKING_API_KEYS here: a deployment is never open by accident.
services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: packing
      POSTGRES_PASSWORD: packing
      POSTGRES_DB: packing
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U packing -d packing"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  service:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: packing-service:latest
    environment:
      PACKING_DATABASE_URL: postgresql://packing:packing@postgres:5432/packing
      PACKING_API_KEYS: ${PACKING_API_KEYS:?set PACKING_API_KEYS to "key:tenant,..."}
      PACKING_WORKERS: ${PACKING_WORKERS:-2}
      PACKING_LOG_LEVEL: ${PACKING_LOG_LEVEL:-info}
    ports:
      - "${PACKING_PUBLISH_PORT:-8000}:8000"
    depends_on:
      postgres:
        condition: service_healthy
    restart: unless-stopped

volumes:
  pgdata:
