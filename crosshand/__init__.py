"""crosshand: cross-embodiment world models for dexterous manipulation.

The import root of every package: `crosshand.core` (the base layer), `crosshand.robots`,
`crosshand.sim`, `crosshand.learn`, `crosshand.plan`, `crosshand.real`, `crosshand.diagnose`, and
the CLI (`crosshand.cli`) on top. The installed package maps the repository's top-level folders
under this root (setup.py's package_dir); a checkout that is only on sys.path, not installed (an
offline GPU node), finds them through the fallback below.
"""
from pathlib import Path as _Path

__version__ = "0.1.0"

_checkout = _Path(__file__).resolve().parent.parent
if (_checkout / "sim" / "__init__.py").is_file() and not (_Path(__file__).parent / "sim").exists():
    __path__.append(str(_checkout))  # crosshand.sim -> <checkout>/sim, crosshand.robots -> <checkout>/robots
