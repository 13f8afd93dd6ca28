#!/usr/bin/env bash
# Makes the Docker base image demcal-base:bookworm (a minimal Debian 12) from Debian's own packages, with no
# image registry: debootstrap --variant=minbase from the apt mirror this machine is configured with, piped into
# `docker import`. The image's apt sources are this machine's Debian sources, so `apt-get` in the Dockerfile
# reaches the same mirror. Does nothing when the image exists (DEMCAL_BASE_IMAGE overrides the tag).
# Needs root (debootstrap), a Docker daemon, and debootstrap (installed with apt-get when missing).
set -euo pipefail
IMAGE="${DEMCAL_BASE_IMAGE:-demcal-base:bookworm}"
if docker image inspect "$IMAGE" >/dev/null 2>&1; then
  echo "base image $IMAGE: present"
  exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "docker_base_image.sh: debootstrap needs root" >&2
  exit 1
fi
if ! command -v debootstrap >/dev/null 2>&1; then
  DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends debootstrap
fi

# The mirror: the first Debian archive in this machine's apt sources (deb822 .sources, then one-line .list).
MIRROR="${DEMCAL_DEBIAN_MIRROR:-}"
SOURCES_FILE=""
if [ -z "$MIRROR" ]; then
  for file in /etc/apt/sources.list.d/*.sources; do
    [ -f "$file" ] || continue
    uri=$(awk '/^URIs:/ {for (i = 2; i <= NF; i++) if ($i ~ /\/debian\/?$/) {print $i; exit}}' "$file")
    if [ -n "$uri" ]; then MIRROR="$uri"; SOURCES_FILE="$file"; break; fi
  done
fi
if [ -z "$MIRROR" ]; then
  for file in /etc/apt/sources.list /etc/apt/sources.list.d/*.list; do
    [ -f "$file" ] || continue
    uri=$(awk '$1 == "deb" && $0 ~ /bookworm/ {for (i = 2; i <= NF; i++) if ($i ~ /^(https?|file):/ && $i ~ /\/debian\/?$/) {print $i; exit}}' "$file")
    if [ -n "$uri" ]; then MIRROR="$uri"; SOURCES_FILE="$file"; break; fi
  done
fi
MIRROR="${MIRROR:-http://deb.debian.org/debian}"
echo "base image $IMAGE: debootstrap --variant=minbase bookworm from $MIRROR"

ROOTFS=$(mktemp -d /tmp/demcal-base-XXXXXX)
trap 'rm -rf "$ROOTFS"' EXIT
debootstrap --variant=minbase bookworm "$ROOTFS" "$MIRROR" >"$ROOTFS.log" 2>&1 || {
  echo "debootstrap failed; its log ($ROOTFS.log) ends:" >&2
  tail -n 30 "$ROOTFS.log" >&2
  exit 1
}
rm -f "$ROOTFS.log"
# The host's Debian sources (bookworm, -updates, -security: the same mirror) replace debootstrap's one line.
case "$SOURCES_FILE" in
  *.sources)
    rm -f "$ROOTFS/etc/apt/sources.list"
    grep -v '^#' "$SOURCES_FILE" >"$ROOTFS/etc/apt/sources.list.d/debian.sources" ;;
  ?*)
    grep -E '^deb .*(bookworm|stable)' "$SOURCES_FILE" | grep -E '/debian(-security)?/? ' >"$ROOTFS/etc/apt/sources.list" ;;
esac
# As Docker's own Debian images: no cached package lists or downloads in the layer, no recommends.
rm -rf "$ROOTFS"/var/lib/apt/lists/* "$ROOTFS"/var/cache/apt/archives/*.deb
printf 'APT::Install-Recommends "false";\nAPT::Install-Suggests "false";\n' \
  >"$ROOTFS/etc/apt/apt.conf.d/90demcal-no-recommends"
# dpkg without an fsync per file (as Docker's Debian images once had it): a layer is written whole or not at all.
echo force-unsafe-io >"$ROOTFS/etc/dpkg/dpkg.cfg.d/90demcal-unsafe-io"
tar --numeric-owner -C "$ROOTFS" -c . | docker import \
  --change 'ENV LANG=C.UTF-8' --change 'CMD ["bash"]' \
  --message "debootstrap --variant=minbase bookworm $MIRROR" - "$IMAGE" >/dev/null
echo "base image $IMAGE: made ($(docker image inspect -f '{{.Size}}' "$IMAGE" | awk '{printf "%.0f MB", $1 / 1e6}'))"
