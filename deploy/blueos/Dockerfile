# usv-companion as a BlueOS extension: the companion service and its live page.
#
# Build from the repository root, for the Raspberry Pi and for a PC (no builder runs in this
# project's CI; README "Live view and BlueOS" says how):
#   docker buildx build --platform linux/arm64,linux/amd64 -f deploy/blueos/Dockerfile \
#       -t YOURUSER/usv-companion:0.1.0 --push .
#
# The LABELs are what BlueOS reads (bluerobotics/BlueOS-Extensions-Repository, README.md and
# blueos_repository/extension/extension.py, Extension.__create_version_from_tag_blob: version,
# permissions, authors, company, type, tags, requirements). `permissions` is the Docker
# Engine API's container-create body (BlueOS's kraken creates the container with it): host
# networking, so the service reaches BlueOS's MAVLink router on 127.0.0.1 and BlueOS's helper
# finds the page on its port; binds for the missions, the keys and the runs.
FROM python:3.11-slim-bookworm

WORKDIR /app
COPY pyproject.toml README.md ./
COPY usv_companion ./usv_companion
COPY sitl ./sitl
COPY config ./config
RUN pip install --no-cache-dir . && mkdir -p /missions /keys /runs

LABEL version="0.1.0"
LABEL permissions='{\
  "HostConfig": {\
    "NetworkMode": "host",\
    "Binds": [\
      "/usr/blueos/extensions/usv-companion/missions:/missions:rw",\
      "/usr/blueos/extensions/usv-companion/keys:/keys:rw",\
      "/usr/blueos/extensions/usv-companion/runs:/runs:rw"\
    ]\
  }\
}'
LABEL authors='[{"name": "usv-companion developers", "email": ""}]'
LABEL company='{"name": "usv-companion", "about": "Closest safe approach for differential-thrust USVs", "email": ""}'
LABEL type="tool"
LABEL tags='["navigation", "autonomy", "mavlink", "boat"]'
LABEL requirements="core >= 1.1"

# /missions/mission.yaml: the mission (its live section: enabled, address 0.0.0.0); the
# parameters set from the ground station are kept beside it; runs under /runs.
CMD ["usv-companion", "run", "/missions/mission.yaml", "--runs", "/runs", "--params-dir", "/missions"]
