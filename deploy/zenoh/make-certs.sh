#!/bin/sh
# Make a small private CA and the TLS certificates for a hallnav deployment.
#
# Usage:
#   deploy/zenoh/make-certs.sh DIR ROUTER_NAME [ROLE...]
#   deploy/zenoh/make-certs.sh /etc/hallnav/zenoh/tls hallnav-router.example.org edge offboard operator dashboard
#
# Writes into DIR:
#   ca.pem, ca-key.pem              the CA (keep ca-key.pem off the robots)
#   router-cert.pem, router-key.pem the router's certificate; ROUTER_NAME is its
#                                   DNS name (or IP address), which every client
#                                   must use in its tls/<name>:<port> endpoint
#   <role>-cert.pem, <role>-key.pem one client certificate per role for mTLS, with
#                                   CN=<role> (usable as an ACL `cert_common_names`)
# Existing files are kept, so re-running adds roles; delete a certificate to
# renew it. Keys are ECDSA P-256, unencrypted, mode 0600: copy each to the one
# machine that needs it and make it readable by the service
# (chown root:hallnav KEY; chmod 0640 KEY).

set -eu

if [ $# -lt 2 ]; then
    echo "usage: make-certs.sh DIR ROUTER_NAME [ROLE...]" >&2
    exit 2
fi
DIR=$1
ROUTER=$2
shift 2
DAYS=825

mkdir -p "$DIR"
umask 077
cd "$DIR"

key() {
    openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null
}

# sign NAME SUBJECT EXTENSIONS: a certificate for NAME-key.pem signed by the CA,
# unless NAME-cert.pem exists (delete it to renew).
sign() {
    if [ -e "$1-cert.pem" ]; then
        echo "kept $DIR/$1-cert.pem"
        return
    fi
    key "$1-key.pem"
    openssl req -new -key "$1-key.pem" -subj "$2" -out "$1.csr"
    printf '%b\n' "$3" > "$1.ext"
    openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey ca-key.pem -CAcreateserial \
        -days "$DAYS" -extfile "$1.ext" -out "$1-cert.pem" 2>/dev/null
    rm -f "$1.csr" "$1.ext"
    echo "wrote $DIR/$1-cert.pem, $DIR/$1-key.pem"
}

if [ ! -e ca.pem ]; then
    key ca-key.pem
    openssl req -x509 -new -key ca-key.pem -subj "/CN=hallnav CA" -days 3650 -out ca.pem
    echo "wrote $DIR/ca.pem, $DIR/ca-key.pem"
fi

case "$ROUTER" in
    *[!0-9.]*) SAN="DNS:$ROUTER" ;;
    *) SAN="IP:$ROUTER" ;;
esac
sign router "/CN=$ROUTER" "subjectAltName=$SAN\nextendedKeyUsage=serverAuth"

for role in "$@"; do
    sign "$role" "/CN=$role" "extendedKeyUsage=clientAuth"
done
chmod 0644 ca.pem ./*-cert.pem
