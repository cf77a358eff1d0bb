"""Generated hands: the spec -> URDF builder shared with the human hand, and procedural random
hands for embodiment-scaling studies. Importing this package registers the `procedural` hand
generator (uid "procedural/<seed>"); heavy libraries are imported only when a hand is built."""
from crosshand.robots.procedural.hands import procedural_description  # noqa: F401  (registers "procedural")
