# The service behind an Eclipse Zenoh router.  Robots connect to the router (tcp/<host>:7447) and
# publish frames on fcm/<robot>/frame; results come back on fcm/<robot>/detections.  HTTP on 8000.
#
#   docker compose up -d --build        # then: curl localhost:8000/readyz
#
# ZENOH_TAG picks the router release (default latest; pin a 1.x release in production);
# ZENOH_PORT and FCM_PEOPLE_HTTP_PORT move the published ports (default 7447 and 8000).
services:
  zenoh:
    image: eclipse/zenoh:${ZENOH_TAG:-latest}
    init: true
    restart: unless-stopped
    ports:
      - "${ZENOH_PORT:-7447}:7447"          # robots connect here

  fcm-people:
    build: .
    image: fcm-people:latest
    # peer mode (the image's default) connected to the router: the session comes up and retries in
    # the background whatever the router's state, so the service does not depend on start order.
    command: ["serve", "--connect", "tcp/zenoh:7447"]
    environment:
      FCM_PEOPLE_LOG_FORMAT: json
    ports:
      - "${FCM_PEOPLE_HTTP_PORT:-8000}:8000"
    volumes:
      - fcm-state:/var/lib/fcm-people    # the state directory: enrolled targets survive restarts
    depends_on:
      zenoh:
        condition: service_started   # the zenoh image ships no probe to base a healthcheck on
    restart: unless-stopped
    stop_grace_period: 15s
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=2).read()"]
      interval: 10s
      timeout: 3s
      start_period: 30s
      retries: 3

volumes:
  fcm-state:
