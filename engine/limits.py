"""How many footsteps one walk takes: shared with the service's settings, which must not load numpy to read them."""

MIN_FOOTSTEPS = 3
MAX_FOOTSTEPS = 1000
