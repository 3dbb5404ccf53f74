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
