#!/bin/sh
# Make a TEST certificate authority, one certificate + key per identity (CN = identity),
# a zenoh user/password dictionary with random passwords, and ready zenoh configs
# (router.json5, <identity>.json5) made from the shipped templates with absolute paths.
#
#   make-test-certs.sh DIR [IDENTITY ...]
#
# Default identities: router learner driver sim odometry obstacles goals recorder operator.
# ROUTER_NAMES adds subject alternative names to the router's certificate, e.g.
#   ROUTER_NAMES="DNS:robot-pc,IP:192.168.1.10" make-test-certs.sh certs
# (clients check the router's name against the host of their tls/<host>:<port> endpoint).
# DAYS sets the validity [days] (default 365). An existing CA in DIR is kept (run again with a new
# identity to add it); the named identities' files and passwords are replaced.
# This is for tests and labs: keep DIR private (the keys and users.txt are secrets).
set -eu

usage() { echo "usage: $0 DIR [IDENTITY ...]" >&2; exit 2; }
[ $# -ge 1 ] || usage
dir=$1; shift
[ $# -gt 0 ] || set -- router learner driver sim odometry obstacles goals recorder operator
here=$(cd "$(dirname "$0")" && pwd)
days=${DAYS:-365}
names="DNS:localhost,IP:127.0.0.1${ROUTER_NAMES:+,$ROUTER_NAMES}"

umask 077
mkdir -p "$dir"
dir=$(cd "$dir" && pwd)
cd "$dir"

if [ ! -f ca.pem ] || [ ! -f ca-key.pem ]; then  # an existing CA is kept, so identities can be added later
    openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -days "$days" \
        -subj "/CN=khepera test CA" -keyout ca-key.pem -out ca.pem \
        -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
fi
touch users.txt
for id in "$@"; do
    case $id in *[!A-Za-z0-9_.-]*|'') echo "bad identity name: $id" >&2; exit 2;; esac
    if [ "$id" = router ]; then san=$names; else san="DNS:$id"; fi
    printf 'subjectAltName=%s\nbasicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n' \
        "$san" > "$id.ext"
    openssl req -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes -subj "/CN=$id" \
        -keyout "$id-key.pem" -out "$id.csr" 2>/dev/null
    openssl x509 -req -in "$id.csr" -CA ca.pem -CAkey ca-key.pem -CAcreateserial -days "$days" \
        -extfile "$id.ext" -out "$id.pem" 2>/dev/null
    rm -f "$id.csr" "$id.ext"
    if [ "$id" = router ]; then
        sed "s|certs/|$dir/|g" "$here/router-tls.json5" > router.json5
    else
        password=$(openssl rand -hex 16)
        grep -v "^$id:" users.txt > users.tmp || true
        echo "$id:$password" >> users.tmp
        mv users.tmp users.txt
        sed -e "s|certs/|$dir/|g" -e "s|IDENTITY|$id|g" -e "s|PASSWORD|$password|g" \
            "$here/client-tls.json5" > "$id.json5"
    fi
done
rm -f ca.srl
echo "made a test CA, certificates, users.txt and zenoh configs for: $* in $dir" >&2
