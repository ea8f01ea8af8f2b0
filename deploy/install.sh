#!/bin/sh
# Install hallnav's systemd units and configs on a robot or a server.
#
# Usage:
#   sudo deploy/install.sh                      # install into /, daemon-reload
#   sudo deploy/install.sh --bin /opt/hallnav/venv/bin/hallnav
#   deploy/install.sh --dry-run                 # print what would be done
#   deploy/install.sh --prefix /tmp/image       # stage into a root (image, package)
#
# What it does (every step is idempotent; run it again after an upgrade):
#   * creates the system user and group `hallnav` (home /var/lib/hallnav, no
#     login shell) and adds it to `video` for the cameras;
#   * copies deploy/zenoh/* to /etc/hallnav/zenoh/ and deploy/config/*.yaml to
#     /etc/hallnav/, keeping any file that already exists there (your edits and
#     passwords survive an upgrade; --force overwrites them);
#   * rewrites the relative paths in router.json5 (credentials, tls/) to
#     absolute ones, so that `zenohd -c /etc/hallnav/zenoh/router.json5` works too;
#   * copies the units to /etc/systemd/system/ (always: local changes belong
#     in drop-ins, `systemctl edit hallnav-edge`), pointing ExecStart at --bin;
#   * runs `systemctl daemon-reload`.
# It enables nothing: which services run where is the site's choice (see the
# end of the output).
#
# With --prefix no user is created and systemd is not touched; the files keep
# their final paths (/etc/hallnav/...) inside, as a package would.

set -eu

PREFIX=""
DRY_RUN=0
FORCE=0
BIN=/usr/local/bin/hallnav
HERE=$(cd "$(dirname "$0")" && pwd)

usage() {
    sed -n '2,/^$/s/^# \{0,1\}//p' "$0"
}

while [ $# -gt 0 ]; do
    case "$1" in
        --prefix) [ $# -ge 2 ] || { echo "install.sh: --prefix needs a directory" >&2; exit 2; }
                  PREFIX=${2%/}; shift 2 ;;
        --prefix=*) PREFIX=${1#--prefix=}; PREFIX=${PREFIX%/}; shift ;;
        --bin) [ $# -ge 2 ] || { echo "install.sh: --bin needs the path of the hallnav command" >&2; exit 2; }
               BIN=$2; shift 2 ;;
        --bin=*) BIN=${1#--bin=}; shift ;;
        --dry-run|-n) DRY_RUN=1; shift ;;
        --force) FORCE=1; shift ;;
        -h|--help) usage; exit 0 ;;
        *) echo "install.sh: unknown option '$1' (expected --prefix DIR, --bin PATH, --dry-run, --force)" >&2
           exit 2 ;;
    esac
done

case "$BIN" in
    /*) ;;
    *) echo "install.sh: --bin must be an absolute path, got '$BIN'" >&2; exit 2 ;;
esac

ETC=$PREFIX/etc/hallnav
UNITS=$PREFIX/etc/systemd/system

# Print a command, and run it unless this is a dry run.
run() {
    echo "+ $*"
    [ "$DRY_RUN" -eq 1 ] || "$@"
}

# Owner options for install(1): root:hallnav when installing for real as root.
owner() {
    if [ -z "$PREFIX" ] && [ "$(id -u)" -eq 0 ]; then
        echo "-o root -g hallnav"
    fi
}

if [ -z "$PREFIX" ] && [ "$DRY_RUN" -eq 0 ] && [ "$(id -u)" -ne 0 ]; then
    echo "install.sh: run as root to install into / (or use --prefix DIR / --dry-run)" >&2
    exit 1
fi

# ---- user ------------------------------------------------------------------
if [ -n "$PREFIX" ]; then
    echo "# --prefix: not creating the hallnav user (create it on the target)"
elif id hallnav >/dev/null 2>&1; then
    echo "# user hallnav exists"
else
    run useradd --system --user-group --home-dir /var/lib/hallnav --no-create-home \
        --shell /usr/sbin/nologin --comment "hallnav services" hallnav
fi
if [ -z "$PREFIX" ] && getent group video >/dev/null 2>&1; then
    if ! id -nG hallnav 2>/dev/null | tr ' ' '\n' | grep -qx video; then
        run usermod -a -G video hallnav
    fi
fi

# ---- configs -----------------------------------------------------------------
# shellcheck disable=SC2046
run install -d -m 0750 $(owner) "$ETC" "$ETC/zenoh"

# install_config SRC DEST MODE: copy unless DEST exists (or --force).
install_config() {
    if [ -e "$2" ] && [ "$FORCE" -eq 0 ]; then
        echo "# kept existing $2"
        return
    fi
    # shellcheck disable=SC2046
    run install -m "$3" $(owner) "$1" "$2"
}

for f in "$HERE"/zenoh/*.json5 "$HERE"/zenoh/README.md; do
    [ -e "$f" ] || continue
    install_config "$f" "$ETC/zenoh/$(basename "$f")" 0640
done
install_config "$HERE/zenoh/credentials.txt" "$ETC/zenoh/credentials.txt" 0640
for f in "$HERE"/config/*.yaml; do
    [ -e "$f" ] || continue
    install_config "$f" "$ETC/$(basename "$f")" 0640
done
if [ -d "$HERE/maps" ]; then
    run install -d -m 0755 "$ETC/maps"
    for f in "$HERE"/maps/*.yaml; do
        [ -e "$f" ] || continue
        install_config "$f" "$ETC/maps/$(basename "$f")" 0644
    done
fi

# zenohd resolves relative paths against its working directory, hallnav
# router against the config's folder: make the installed paths absolute for both.
if [ "$DRY_RUN" -eq 1 ]; then
    echo "+ point $ETC/zenoh/router.json5 at /etc/hallnav/zenoh/credentials.txt and tls/"
else
    sed -i -e 's#dictionary_file: "credentials.txt"#dictionary_file: "/etc/hallnav/zenoh/credentials.txt"#' \
           -e 's#: "tls/#: "/etc/hallnav/zenoh/tls/#' "$ETC/zenoh/router.json5"
fi

# ---- units -------------------------------------------------------------------
run install -d -m 0755 "$UNITS"
for f in "$HERE"/systemd/*.service; do
    dest="$UNITS/$(basename "$f")"
    if [ "$DRY_RUN" -eq 1 ]; then
        echo "+ install $f -> $dest (ExecStart: $BIN)"
        continue
    fi
    tmp="$dest.tmp.$$"
    sed "s#/usr/local/bin/hallnav#$BIN#g" "$f" > "$tmp"
    chmod 0644 "$tmp"
    mv "$tmp" "$dest"
    echo "+ installed $dest"
done

if [ -z "$PREFIX" ] && [ -d /run/systemd/system ]; then
    run systemctl daemon-reload
else
    echo "# systemd is not running here (or --prefix): skipped systemctl daemon-reload"
fi

if [ ! -x "$BIN" ]; then
    echo "warning: $BIN does not exist or is not executable; install hallnav there or pass --bin" >&2
fi
if grep -q 'CHANGE-ME' "$ETC/zenoh/credentials.txt" 2>/dev/null; then
    echo "warning: $ETC/zenoh/credentials.txt still has the demo passwords: change them" \
         "(and the matching password in each $ETC/zenoh/<role>.json5)" >&2
fi

cat <<EOF

Next steps:
  edit /etc/hallnav/zenoh/*.json5 (router address, passwords) and /etc/hallnav/*.yaml
  router/server:  systemctl enable --now hallnav-router hallnav-offboard
  robot:          systemctl enable --now hallnav-edge
  logs:           journalctl -u hallnav-edge -f
EOF
