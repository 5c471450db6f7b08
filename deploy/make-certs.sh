#!/usr/bin/env bash
# Make a test CA and a router certificate for TLS links (openssl; not for production keys).
# Usage: deploy/make-certs.sh OUT_DIR [SAN ...] [-- CLIENT_CN ...]
#   SAN        names and addresses clients use to reach the router, e.g. localhost
#              127.0.0.1 10.0.0.1 router.lab (default: localhost 127.0.0.1); an entry
#              that looks like an IPv4/IPv6 address becomes IP:..., anything else DNS:...
#   CLIENT_CN  optional client certificates for mutual TLS (CN=<name>, e.g. agent-1)
# Writes OUT_DIR/ca.pem ca.key router.pem router.key [<cn>.pem <cn>.key]; keys are 0600.
set -euo pipefail
[ $# -ge 1 ] || { echo "usage: $0 OUT_DIR [SAN ...] [-- CLIENT_CN ...]" >&2; exit 2; }
out="$1"; shift
sans=(); clients=()
while [ $# -gt 0 ]; do
  if [ "$1" = "--" ]; then shift; clients=("$@"); break; fi
  sans+=("$1"); shift
done
[ ${#sans[@]} -gt 0 ] || sans=(localhost 127.0.0.1)
mkdir -p "$out"; cd "$out"
umask 077
san=""
for s in "${sans[@]}"; do
  if [[ "$s" =~ ^[0-9.]+$ || "$s" == *:* ]]; then san+="IP:$s,"; else san+="DNS:$s,"; fi
done
san="${san%,}"
openssl req -x509 -newkey rsa:2048 -nodes -keyout ca.key -out ca.pem -days 365 \
  -subj "/CN=nashteam-test-ca" 2>/dev/null
sign() {  # sign NAME CN [SAN]
  openssl req -newkey rsa:2048 -nodes -keyout "$1.key" -out "$1.csr" -subj "/CN=$2" 2>/dev/null
  if [ -n "${3:-}" ]; then printf "subjectAltName=%s\n" "$3" > "$1.ext"; else : > "$1.ext"; fi
  openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -out "$1.pem" \
    -days 365 -extfile "$1.ext" 2>/dev/null
  rm -f "$1.csr" "$1.ext"
}
sign router nashteam-router "$san"
for cn in "${clients[@]}"; do sign "$cn" "$cn"; done
chmod 644 ca.pem router.pem
echo "$(pwd): ca.pem router.pem router.key (subjectAltName $san)${clients:+ clients: ${clients[*]}}"
