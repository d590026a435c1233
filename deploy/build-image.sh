#!/usr/bin/env bash
# Builds the granflow-server container image from nothing, without a Docker
# engine or an image registry: Debian's podman and buildah, as root.
#
#   1. the base image localhost/granflow-base:bookworm: debootstrap (minbase)
#      of Debian 12 from the mirror apt uses here, packed into a tarball and
#      `podman import`ed;
#   2. the image localhost/granflow:latest from deploy/Containerfile
#      (multi-stage: build, then runtime), with a build context of the
#      repository's files only (tracked, plus untracked that git does not
#      ignore), so no build tree goes in.
#
# Idempotent: an existing base image is kept (the tarball is kept too, so a
# removed image is re-imported without a new debootstrap); the image build
# reuses buildah's cached layers when nothing changed.
#
# usage: deploy/build-image.sh [--rebuild-base] [--base-only] [--no-cache]
# env:   GRANFLOW_IMAGE      (default localhost/granflow:latest)
#        GRANFLOW_BASE_IMAGE (default localhost/granflow-base:bookworm)
#        GRANFLOW_DEPLOY_CACHE (default /var/cache/granflow-deploy: the base tarball)
#        GRANFLOW_DEBIAN_MIRROR, GRANFLOW_DEBIAN_SECURITY_MIRROR (default: from
#        /etc/apt/sources.list and /etc/apt/sources.list.d/)
#        JOBS (compile jobs in the build stage, default 2)
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/.." && pwd)
IMAGE=${GRANFLOW_IMAGE:-localhost/granflow:latest}
BASE=${GRANFLOW_BASE_IMAGE:-localhost/granflow-base:bookworm}
CACHE=${GRANFLOW_DEPLOY_CACHE:-/var/cache/granflow-deploy}
JOBS=${JOBS:-2}
SUITE=bookworm
rebuild_base=0
base_only=0
cache_flag=()
for a in "$@"; do
  case "$a" in
    --rebuild-base) rebuild_base=1 ;;
    --base-only) base_only=1 ;;
    --no-cache) cache_flag=(--no-cache) ;;
    -h|--help) sed -n '2,26p' "$0"; exit 0 ;;
    *) echo "build-image.sh: unknown argument '$a'" >&2; exit 2 ;;
  esac
done

if [ "$(id -u)" -ne 0 ]; then
  echo "build-image.sh: run as root (podman/buildah with chroot isolation, debootstrap)" >&2
  exit 2
fi

bash "$root/scripts/setup.sh" deploy

# The Debian mirror apt uses: the first URI in apt's sources (one-line or
# deb822 form) that serves the suite $SUITE from a .../debian archive.
apt_uris() {
  local f
  for f in /etc/apt/sources.list /etc/apt/sources.list.d/*.list /etc/apt/sources.list.d/*.sources; do
    [ -r "$f" ] || continue
    case "$f" in
      *.sources) awk 'tolower($1)=="uris:"{for(i=2;i<=NF;i++)print $i}' "$f" ;;
      *) awk '$1=="deb"{for(i=2;i<=NF;i++) if ($i ~ /^[a-z]+:\/\//) {print $i; break}}' "$f" ;;
    esac
  done
}
mirror=${GRANFLOW_DEBIAN_MIRROR:-$(apt_uris | grep -E '/debian/?$' | head -n1 || true)}
security=${GRANFLOW_DEBIAN_SECURITY_MIRROR:-$(apt_uris | grep -E '/debian-security/?$' | head -n1 || true)}
mirror=${mirror%/}
security=${security%/}
if [ -z "$mirror" ]; then
  echo "build-image.sh: no Debian mirror in apt's sources; set GRANFLOW_DEBIAN_MIRROR" >&2
  exit 1
fi

# ---------------------------------------------------------------------------
# 1. The base image.
tarball="$CACHE/granflow-base-$SUITE.tar"
if [ $rebuild_base -eq 1 ]; then
  rm -f "$tarball"
  podman image rm -f "$BASE" >/dev/null 2>&1 || true
fi
if podman image exists "$BASE"; then
  echo "base: $BASE present"
else
  if [ ! -s "$tarball" ]; then
    echo "base: debootstrap $SUITE from $mirror"
    mkdir -p "$CACHE"
    rootfs=$(mktemp -d "$CACHE/rootfs.XXXXXX")
    trap 'rm -rf "$rootfs"' EXIT
    chmod 0755 "$rootfs"   # the image's / (mktemp made it 0700)
    debootstrap --variant=minbase --components=main "$SUITE" "$rootfs" "$mirror" \
      > "$CACHE/debootstrap.log" 2>&1 || { tail -n 20 "$CACHE/debootstrap.log" >&2; exit 1; }
    # apt inside the image: the same mirror, with updates and security.
    {
      echo "deb $mirror $SUITE main"
      echo "deb $mirror $SUITE-updates main"
      if [ -n "$security" ]; then echo "deb $security $SUITE-security main"; fi
    } > "$rootfs/etc/apt/sources.list"
    # Smaller layers: no docs, man pages or locales from later installs.
    cat > "$rootfs/etc/dpkg/dpkg.cfg.d/01-granflow-nodoc" <<'CFG'
path-exclude /usr/share/doc/*
path-include /usr/share/doc/*/copyright
path-exclude /usr/share/man/*
path-exclude /usr/share/info/*
path-exclude /usr/share/locale/*
path-include /usr/share/locale/locale.alias
CFG
    cat > "$rootfs/etc/apt/apt.conf.d/01-granflow" <<'CFG'
APT::Install-Recommends "false";
APT::Install-Suggests "false";
Acquire::Languages "none";
CFG
    rm -rf "$rootfs"/var/lib/apt/lists/* "$rootfs"/var/cache/apt/archives/*.deb \
           "$rootfs"/var/cache/apt/*.bin "$rootfs"/var/log/* "$rootfs"/tmp/*
    # debootstrap's in-chroot files that do not belong in an image
    : > "$rootfs/etc/hostname"
    rm -f "$rootfs/etc/resolv.conf"
    tar --numeric-owner --xattrs -C "$rootfs" -cf "$tarball.tmp" .
    mv "$tarball.tmp" "$tarball"
    rm -rf "$rootfs"
    trap - EXIT
  fi
  echo "base: podman import $tarball -> $BASE"
  podman import --change 'CMD ["/bin/bash"]' --change 'ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin' \
    "$tarball" "$BASE" >/dev/null
fi

[ $base_only -eq 1 ] && exit 0

# ---------------------------------------------------------------------------
# 2. The image. The context: the repository's files (tracked and untracked
# but not ignored, as the working tree has them), nothing else.
ctx=$(mktemp -d /var/tmp/granflow-context.XXXXXX)
trap 'rm -rf "$ctx"' EXIT
(cd "$root" && git ls-files -z --cached --others --exclude-standard \
   | xargs -0 -r sh -c 'for f; do [ -e "$f" ] && printf "%s\0" "$f"; done' sh \
   | tar --null -T - -cf -) | tar -C "$ctx" -xf -
echo "image: build $IMAGE (context $(du -sh "$ctx" | cut -f1))"
start=$(date +%s)
buildah bud --isolation chroot --format docker --layers "${cache_flag[@]}" \
  --build-arg BASE="$BASE" --build-arg JOBS="$JOBS" \
  -f "$ctx/deploy/Containerfile" -t "$IMAGE" "$ctx"
echo "image: $IMAGE built in $(( $(date +%s) - start )) s"
podman image inspect "$IMAGE" --format 'image: {{.Id}} {{.Size}} bytes'
podman image ls --filter reference="$IMAGE" --format 'image: {{.Repository}}:{{.Tag}} {{.Size}}'
# Untagged layers of earlier builds stay as the build cache; `podman image
# prune` removes them.
