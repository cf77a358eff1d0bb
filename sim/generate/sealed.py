"""Sealed hidden parameters of the measured-domain profile: nothing in the data folder, and no
published seed, lets anyone recompute a label.

The episode seed is published (each data file's `seed` attribute, and the config's `seed` from
which every episode seed derives), and so is the simulation; if the hidden draws came from that
seed, the prior (or a guess of it) would reproduce every label exactly. So every random draw that
a label records (the prior's values, the calibration-error directions, the sensor noise stream)
is seeded by `sealed_seed(secret, episode seed)`: a keyed hash with a 256-bit secret that lives
only in the labels folder (SECRET_FILE), next to the labels and the full resolved config
(CONFIG_FILE, the hidden keys included). The actions stay on the published seed: they are in the
data file anyway.

The secret is drawn once per labels folder (or given as `domain.secret`, e.g. to reproduce a
benchmark), written before the first label, and reused on every resume; a labels folder that has
labels but no secret, or a `domain.secret` that disagrees with the stored one, is refused.
"""
from __future__ import annotations

import hashlib
import json
import secrets
from pathlib import Path

from crosshand.core.errors import ConfigError
from crosshand.sim.generate.seeds import SEED_BITS

SECRET_FILE = "generate_secret.json"
CONFIG_FILE = "generate_config.yaml"  # the full resolved config (hidden keys included)
SUMMARY_FILE = "generate_summary.json"  # the full summary (failure messages may name hidden values)
SECRET_KEY = "domain.secret"  # never written to the data folder, nor to the labels' copies of the config


def sealed_seed(secret: str, seed: int, stream: int = 0) -> int:
    """A seed for the hidden draws of one episode: blake2b keyed with the secret, so it cannot be
    computed from the published episode seed."""
    if not secret:
        raise ValueError("sealed_seed needs the labels folder's secret")
    h = hashlib.blake2b(f"{int(seed)}/{int(stream)}".encode(), key=bytes.fromhex(secret)[:64], digest_size=8)
    return int.from_bytes(h.digest(), "little") % (1 << SEED_BITS)


def _has_labels(labels: Path) -> bool:
    return labels.is_dir() and any(p.suffix == ".json" and p.name not in (SECRET_FILE, SUMMARY_FILE)
                                   for p in labels.iterdir())


def stored_secret(labels: str | Path) -> str:
    """The labels folder's secret, or "" when it has none yet."""
    path = Path(labels) / SECRET_FILE
    if not path.is_file():
        return ""
    try:
        return str(json.loads(path.read_text())["secret"])
    except (ValueError, KeyError, TypeError) as e:
        raise ConfigError(f"{path}: unreadable secret ({e}); the labels of this folder cannot be extended") from None


def resolve_secret(labels: str | Path, given: str = "") -> tuple[str, bool]:
    """(the secret to use, whether it must still be written). Writes nothing."""
    labels = Path(labels)
    if given:
        try:
            if len(bytes.fromhex(given)) < 16:
                raise ValueError
        except ValueError:
            raise ConfigError("domain.secret must be at least 32 hex digits (e.g. python -c "
                              "'import secrets; print(secrets.token_hex(32))')") from None
    stored = stored_secret(labels)
    if stored:
        if given and given != stored:
            raise ConfigError(f"domain.secret differs from the secret stored in {labels / SECRET_FILE}: its labels "
                              f"were drawn with the stored one (use another domain.labels and out for a new dataset)")
        return stored, False
    if _has_labels(labels):
        raise ConfigError(f"{labels} holds labels but no {SECRET_FILE}: the hidden draws of its episodes cannot be "
                          f"continued; use a new domain.labels and out")
    return given or secrets.token_hex(32), True


def write_secret(labels: str | Path, secret: str) -> Path:
    from crosshand.core.atomic import write_bytes_atomic

    return write_bytes_atomic(Path(labels) / SECRET_FILE, (json.dumps({"secret": secret}) + "\n").encode())


def config_text(cfg, hide: list[str] | tuple[str, ...] = ()) -> str:
    """The resolved generate config as YAML without the dotted keys in `hide` (a header names them)
    and never with the secret."""
    import yaml

    from crosshand.core.config import config_to_dict

    d = config_to_dict(cfg)
    gone = []
    for key in list(hide) + [SECRET_KEY]:
        node, parts = d, key.split(".")
        for p in parts[:-1]:
            node = node.get(p) if isinstance(node, dict) else None
        if isinstance(node, dict) and parts[-1] in node:
            del node[parts[-1]]
            if key != SECRET_KEY:
                gone.append(key)
    head = f"# hidden (in the label files): {', '.join(gone)}\n" if gone else ""
    return head + yaml.safe_dump(d, sort_keys=False)
