#!/usr/bin/env bash
# Real Blender binaries as users run them: Debian's `blender` package in a debootstrap chroot,
# one per Debian suite, cached under .cache/<suite>-blender. The suites the tests use:
#   trixie  Debian 13, blender 4.3
#   sid     Debian unstable, blender 5.2
#
#   tools/real_blender.sh setup             create the chroot (idempotent; fast when cached)
#   tools/real_blender.sh run CMD [ARG...]  run CMD inside the chroot, e.g. `run blender -v`
#   tools/real_blender.sh path              print the chroot directory
#
# The suite is $LIESUB_SUITE (default trixie): `LIESUB_SUITE=sid tools/real_blender.sh setup`.
#
# `run` uses a private mount namespace (unshare): /proc, /dev, /tmp and the repository are
# bind-mounted at their host paths, so host paths (the built zip, pytest's temporary
# directories under /tmp) are valid inside, and every mount disappears when CMD exits.
# The environment is passed through (BLENDER_USER_RESOURCES etc.), HOME is the chroot's /root.
#
# Needs root. The mirror can be overridden with LIESUB_MIRROR, the directory holding the
# chroots with LIESUB_CACHE (default .cache in the repository), one chroot's path with
# LIESUB_CHROOT.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
MIRROR="${LIESUB_MIRROR:-http://deb.debian.org/debian}"
SUITE="${LIESUB_SUITE:-trixie}"
CACHE="${LIESUB_CACHE:-$REPO/.cache}"
ROOT="${LIESUB_CHROOT:-$CACHE/$SUITE-blender}"
PACKAGES="blender libegl1 libegl-mesa0 python3-numpy"
case "$SUITE" in
    # Blender 5.2's extension manager imports cattrs and requests when it starts: without them
    # it prints a traceback (installing a zip still works).
    sid | unstable) PACKAGES="$PACKAGES python3-cattr python3-requests" ;;
esac
STAMP="$ROOT/.liesub-ready"

log() { echo "real_blender: $*" >&2; }

need_root() {
    if [ "$(id -u)" != 0 ]; then
        log "must run as root (debootstrap and chroot need it)"
        exit 1
    fi
}

host_tools() {
    if ! command -v debootstrap >/dev/null 2>&1; then
        log "installing debootstrap on the host"
        apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null
    fi
}

# Run a command in the chroot with the kernel file systems mounted (private namespace).
in_chroot() {
    local root="$1"
    shift
    unshare --mount --propagation private -- /bin/bash -c '
        set -e
        root="$1"; repo="$2"; shift 2
        mount -t proc proc "$root/proc"
        mount --rbind /dev "$root/dev"
        mount -t sysfs sysfs "$root/sys" 2>/dev/null || true
        mkdir -p "$root/tmp" "$root$repo"
        mount --bind /tmp "$root/tmp"
        mount --bind "$repo" "$root$repo"
        exec chroot "$root" /usr/bin/env HOME=/root LANG=C.UTF-8 \
            PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
            /bin/sh -c "cd \"\$0\" 2>/dev/null || cd /; exec \"\$@\"" "$PWD" "$@"
    ' in_chroot "$root" "$REPO" "$@"
}

# Small fixes applied to every tree (new or cached): Blender reads the mount table; apt in
# the chroot accepts a Release file past its Valid-Until date (a mirror's sid can be, and the
# tests install more packages later: Xvfb, pytest). The signatures are still checked;
# debootstrap itself checks them and not Valid-Until.
fixups() {
    local root="$1"
    [ -e "$root/etc/mtab" ] || [ -L "$root/etc/mtab" ] || ln -s ../proc/self/mounts "$root/etc/mtab"
    local conf="$root/etc/apt/apt.conf.d/99liesub-valid-until"
    [ -f "$conf" ] || echo 'Acquire::Check-Valid-Until "false";' >"$conf"
}

ready() {
    [ -f "$STAMP" ] && [ -x "$ROOT/usr/bin/blender" ]
}

setup() {
    need_root
    if ready; then
        fixups "$ROOT"
        log "cached chroot at $ROOT ($(cat "$STAMP"))"
        return 0
    fi
    host_tools
    local work="$ROOT.partial"
    # A partial tree from an interrupted run is not trusted: start again.
    rm -rf --one-file-system "$work"
    mkdir -p "$(dirname "$ROOT")"
    log "debootstrap $SUITE from $MIRROR into $work"
    # In a private mount namespace: the /proc and /sys that debootstrap mounts inside the
    # target vanish with it, even if it is killed.
    unshare --mount --propagation private -- \
        debootstrap --variant=minbase "$SUITE" "$work" "$MIRROR" >"$work.log" 2>&1 || {
        tail -n 30 "$work.log" >&2
        log "debootstrap failed (full log: $work.log)"
        exit 1
    }
    fixups "$work"
    log "apt-get install --no-install-recommends $PACKAGES"
    in_chroot "$work" /bin/sh -c "
        set -e
        export DEBIAN_FRONTEND=noninteractive
        apt-get update -qq
        apt-get install -y -qq --no-install-recommends $PACKAGES >/dev/null
        apt-get clean
        rm -rf /var/lib/apt/lists/*
    "
    local version
    version="$(in_chroot "$work" blender --version 2>/dev/null | head -n 1)"
    case "$version" in
        Blender*) ;;
        *) log "blender does not start in the chroot: '$version'"; exit 1 ;;
    esac
    echo "$version" >"$work/.liesub-ready"
    rm -rf --one-file-system "$ROOT"
    mv "$work" "$ROOT"
    rm -f "$work.log"
    log "ready: $version at $ROOT"
}

case "${1:-}" in
    setup)
        setup
        ;;
    run)
        shift
        need_root
        if ! ready; then
            log "no chroot at $ROOT: run 'tools/real_blender.sh setup' (make real-blender)"
            exit 1
        fi
        fixups "$ROOT"
        in_chroot "$ROOT" "$@"
        ;;
    path)
        echo "$ROOT"
        ;;
    *)
        echo "usage: $0 setup | run CMD [ARG...] | path" >&2
        exit 2
        ;;
esac
