#!/usr/bin/env bash
# Makes a run's CA and one certificate for its nodes (coordinator, workers,
# clients), for mutual TLS (--tls_cert, --tls_key, --tls_ca).
#
#   deploy/make_certs.sh OUT_DIR [EXTRA_DNS_NAME ...]
#
# Writes OUT_DIR/ca.crt, ca.key (keep it safe: it admits new members),
# node.crt and node.key. The certificate carries the DNS name "mlin" (what
# clients verify: --tls_server_name), localhost and 127.0.0.1, plus any extra
# names given. To give different holders different certificates, run the
# last two openssl commands again with another CN.
set -euo pipefail
out=${1:?usage: make_certs.sh OUT_DIR [EXTRA_DNS_NAME ...]}
shift
mkdir -p "$out"
cd "$out"
san="DNS:mlin,DNS:localhost,IP:127.0.0.1"
for n in "$@"; do san="$san,DNS:$n"; done
openssl req -x509 -newkey rsa:2048 -nodes -sha256 -days 3650 \
  -keyout ca.key -out ca.crt -subj "/CN=mlin run CA" 2>/dev/null
openssl req -newkey rsa:2048 -nodes -sha256 -keyout node.key -out node.csr \
  -subj "/CN=mlin node" 2>/dev/null
printf 'subjectAltName=%s\nextendedKeyUsage=serverAuth,clientAuth\nbasicConstraints=CA:FALSE\n' \
  "$san" > node.ext
openssl x509 -req -in node.csr -CA ca.crt -CAkey ca.key -CAcreateserial -sha256 \
  -days 825 -extfile node.ext -out node.crt 2>/dev/null
rm -f node.csr node.ext ca.srl
chmod 600 ca.key node.key
echo "wrote $out/{ca.crt,ca.key,node.crt,node.key} (SAN $san)"
