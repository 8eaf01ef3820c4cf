#!/bin/sh
# Installs deploy/zenoh into DEST (default /etc/uwbf/zenoh) with a fresh random password per role:
# the router configs, the dictionaries (drone-users.txt, ground-users.txt) and clients/<role>.json5.
# Run it once and copy the same DEST to the drone and to the ground station (the ground router's and the
# viewer's passwords must match on both sides).
#   sudo deploy/zenoh/make-credentials.sh [DEST]
set -eu
SRC=$(cd "$(dirname "$0")" && pwd)
DEST=${1:-/etc/uwbf/zenoh}
mkdir -p "$DEST/clients"
cp "$SRC/drone-router.json5" "$SRC/ground-router.json5" "$DEST/"
cp "$SRC"/clients/*.json5 "$DEST/clients/"
cp "$SRC/drone-users.example.txt" "$DEST/drone-users.txt"
cp "$SRC/ground-users.example.txt" "$DEST/ground-users.txt"
roles=$(cut -d: -f1 "$SRC/drone-users.example.txt" "$SRC/ground-users.example.txt" | sort -u)
files="$DEST/drone-router.json5 $DEST/ground-router.json5 $DEST/drone-users.txt $DEST/ground-users.txt $(ls "$DEST"/clients/*.json5)"
for role in $roles; do
    pw=$(od -An -N18 -tx1 /dev/urandom | tr -d ' \n')
    for f in $files; do
        sed -i "s/CHANGE-ME-$role\([\":]\|$\)/$pw\1/g" "$f"
    done
done
if grep -l "CHANGE-ME" $files >/dev/null 2>&1; then
    echo "make-credentials: placeholders left in: $(grep -l CHANGE-ME $files)" >&2
    exit 1
fi
chmod 0640 $files
if getent group uwbf >/dev/null 2>&1; then chgrp uwbf $files; fi
echo "make-credentials: wrote $DEST (copy it to the drone and the ground station)"
