"""Exception types. Each names what is wrong and, where it can, what to do about it."""


class CrosshandError(Exception):
    """Base of every error this project raises on bad input or failed physics."""


class ConfigError(CrosshandError, ValueError):
    """A config file or override is malformed: unknown key, wrong type, bad value."""


class AssetError(CrosshandError, FileNotFoundError):
    """A URDF, mesh or asset root is missing or malformed."""


class SchemaError(CrosshandError, ValueError):
    """A data file (h5, checkpoint) has the wrong version, shape, or is truncated or corrupt."""


class StabilityError(CrosshandError, ValueError):
    """A time step exceeds a stability limit (CFL, elastic wave speed)."""


class SimulationError(CrosshandError, RuntimeError):
    """A simulation blew up: NaN/inf, particles left the domain, a robot link went dead."""


class RegistryError(CrosshandError, KeyError):
    """An unknown registry key. The message lists the known keys."""

    def __str__(self) -> str:  # KeyError would repr() the message; show it plainly
        return str(self.args[0]) if self.args else ""
