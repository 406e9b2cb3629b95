#!/usr/bin/env bash
# Makes a run's CA, one certificate for its nodes (coordinator, workers)
# and one for its clients (mlinctl, the Python client), for mutual TLS
# (--tls_cert, --tls_key, --tls_ca).
#
#   deploy/make_certs.sh OUT_DIR [EXTRA_DNS_NAME ...]
#
# Writes OUT_DIR/ca.crt, ca.key (keep it safe: it admits new members),
# node.crt and node.key (common name "mlin node"), client.crt and client.key
# (common name "mlin client"). The node certificate carries the DNS name
# "mlin" (what clients verify: --tls_server_name), localhost and 127.0.0.1,
# plus any extra names given. Both certificates may read a coordinator's
# progress; only the client's may submit or cancel runs on a --serve
# coordinator (its --submit_cn), so a worker's key cannot.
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
openssl req -newkey rsa:2048 -nodes -sha256 -keyout client.key -out client.csr \
  -subj "/CN=mlin client" 2>/dev/null
printf 'extendedKeyUsage=clientAuth\nbasicConstraints=CA:FALSE\n' > client.ext
openssl x509 -req -in client.csr -CA ca.crt -CAkey ca.key -CAcreateserial -sha256 \
  -days 825 -extfile client.ext -out client.crt 2>/dev/null
rm -f node.csr node.ext client.csr client.ext ca.srl
chmod 600 ca.key node.key client.key
echo "wrote $out/{ca.crt,ca.key,node.crt,node.key,client.crt,client.key} (SAN $san)"
