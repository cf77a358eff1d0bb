"""Effects run in a stated order within their stage: by `order` (default: the class's ORDER), ties
in config order, and `after: [names]` places an effect after named ones, e.g. a config's own
effect after an env's floor. Unknown names and cycles are config errors naming the effect."""
import pytest

from crosshand.core.errors import ConfigError
from crosshand.sim.effects import Adhesion, Boundary, Damping, Gravity
from crosshand.sim.mpm.config import SolverConfig, stage_order


def test_order_then_config_order_then_after():
    effects = {"drag": Damping(), "floor": Boundary(faces=["z-"]), "gravity": Gravity(),
               "late": Damping(after=["floor"]), "early_wall": Boundary(order=-5), "glue": Adhesion()}
    assert stage_order(effects, "grid") == ["early_wall", "drag", "gravity", "floor", "late"]
    assert stage_order(effects, "particle") == ["glue"]
    effects["drag"] = Damping(order=150)  # an explicit order past the walls (ORDER 100)
    assert stage_order(effects, "grid") == ["early_wall", "gravity", "floor", "late", "drag"]


def test_after_errors_name_the_effect():
    with pytest.raises(ConfigError, match=r"effects.late.after: no effect 'flor'"):
        SolverConfig(effects={"gravity": Gravity(), "late": Damping(after=["flor"])}).validate()
    with pytest.raises(ConfigError, match="cycle"):
        stage_order({"a": Damping(after=["b"]), "b": Damping(after=["a"])}, "grid")
    with pytest.raises(ConfigError, match="particle stage"):
        stage_order({"glue": Adhesion(), "drag": Damping(after=["glue"])}, "grid")
