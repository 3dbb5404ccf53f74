services:
  server:
    build: .
    image: imflysim:latest
    ports:
      - "8000:8000"   # landing page, REST API, stream, the referee (proxied; viser's own port stays on loopback)
    environment:
      IMFLYSIM_STREAM_HZ: "20"
      # The container binds 0.0.0.0, which the server refuses without access tokens (docs/api.md).
      IMFLYSIM_ADMIN_TOKEN: "${IMFLYSIM_ADMIN_TOKEN:?set IMFLYSIM_ADMIN_TOKEN (docs/console.md)}"
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=3).status == 200 else 1)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s
    restart: unless-stopped

  # `docker compose --profile ray up`: the shards as Ray actors on a Ray cluster of three containers
  # (docs/cluster.md). ray-head runs the Ray head (no CPUs: no shard there) and the server, the lockstep
  # coordinator, which joins the cluster as its driver; ray-worker-1 and -2 each offer one CPU, one shard.
  # Every container runs the same image (Ray wants the same Python and Ray on every machine, and a shard finds
  # its aircraft models at the same path, /app/aircraft). The plain `server` above starts too unless you name
  # the services (`docker compose --profile ray up ray-head ray-worker-1 ray-worker-2`); ray-head's server is on 8001.
  ray-head:
    profiles: ["ray"]
    build: .
    image: imflysim:latest
    hostname: ray-head
    ports:
      - "8001:8000"   # the server of the Ray cluster (landing page, REST, stream, the referee proxied)
    environment: &ray-environment
      IMFLYSIM_ADMIN_TOKEN: "${IMFLYSIM_ADMIN_TOKEN:?set IMFLYSIM_ADMIN_TOKEN (docs/console.md)}"
      # Ray's token authentication: every node of the cluster and the driver present the same token.
      RAY_AUTH_MODE: "token"
      RAY_AUTH_TOKEN: "${RAY_AUTH_TOKEN:?set RAY_AUTH_TOKEN to a shared secret (docs/cluster.md)}"
      IMFLYSIM_RAY_WAIT_S: "120"   # the server waits for the workers to join before it builds the shards
    shm_size: "1gb"   # Ray's object store lives in /dev/shm (Docker's default is 64 MB)
    command:
      - sh
      - -c
      - >-
        ray start --head --port=6379 --num-cpus=0 --include-dashboard=false --disable-usage-stats
        && exec imflysim serve scenarios/default.yaml --host 0.0.0.0 --ray ray-head:6379 --workers 2
  ray-worker-1: &ray-worker
    profiles: ["ray"]
    image: imflysim:latest
    depends_on: [ray-head]
    restart: on-failure   # `ray start` gives up when the head is not up yet
    environment: *ray-environment
    shm_size: "1gb"
    command: ["ray", "start", "--address=ray-head:6379", "--num-cpus=1", "--disable-usage-stats", "--block"]
  ray-worker-2: *ray-worker
