#!/usr/bin/env bash
# Unpack an offline bundle (bench/offline/bundle.py) on a GPU node without a registry:
#   source bench/offline/install.sh .whl/bundle.tar.xz     # sets PYTHONPATH and CROSSHAND_CACHE
# The packages go to a private folder on PYTHONPATH (the node's own torch, numpy, scipy stay as
# they are); sdists are built there with the node's compilers and build tools; the pre-baked
# derived-data caches become $CROSSHAND_CACHE. Run it from the checkout, which goes on PYTHONPATH
# too: crosshand/__init__.py maps the checkout's folders under crosshand.* without an install.
bundle=${1:-.whl/bundle.tar.xz}
root=${CROSSHAND_BUNDLE_DIR:-/tmp/crosshand-bundle}
mkdir -p "$root" && tar -xJf "$bundle" -C "$root" || return 1 2>/dev/null || exit 1
for sdist in "$root"/sdist/*.tar.gz; do
  [ -e "$sdist" ] || continue
  python3 -m pip install -q --no-index --no-deps --no-build-isolation --no-cache-dir --target "$root/site" "$sdist" \
    || { echo "install.sh: building $sdist failed" >&2; return 1 2>/dev/null || exit 1; }
done
export PYTHONPATH="$(pwd):$root/site${PYTHONPATH:+:$PYTHONPATH}"
export CROSSHAND_CACHE=${CROSSHAND_CACHE:-$root/cache}
