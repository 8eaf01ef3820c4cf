#!/bin/sh
# Builds a local Debian bookworm base image with Python for deploy/Dockerfile, without Docker Hub.
#   sudo deploy/make-base-image.sh [IMAGE_TAG]      (default uwbf-base:bookworm)
# Needs root, debootstrap and a running dockerd. The host's CA bundle is copied in so pip can reach PyPI.
set -eu
TAG=${1:-uwbf-base:bookworm}
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
if docker image inspect "$TAG" >/dev/null 2>&1 && [ -z "${FORCE:-}" ]; then
    echo "base image $TAG exists (FORCE=1 to rebuild)"; exit 0
fi
command -v debootstrap >/dev/null || { echo "debootstrap missing: apt-get install -y debootstrap" >&2; exit 1; }
ROOT=$(mktemp -d /tmp/uwbf-rootfs.XXXXXX)
trap 'rm -rf "$ROOT"' EXIT
debootstrap --variant=minbase --include=python3,python3-venv,python3-pip,ca-certificates \
    bookworm "$ROOT" "$MIRROR"
if [ -f /etc/ssl/certs/ca-certificates.crt ]; then
    cp /etc/ssl/certs/ca-certificates.crt "$ROOT/etc/ssl/certs/ca-certificates.crt"
fi
rm -rf "$ROOT/var/cache/apt/archives/"*.deb "$ROOT/var/lib/apt/lists/"* || true
tar -C "$ROOT" -c . | docker import \
    --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    --change 'CMD ["/bin/bash"]' - "$TAG"
echo "base image $TAG ready"
