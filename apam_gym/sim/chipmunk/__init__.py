"""pymunk's (Munk2D's) C structs read and written from compiled code: the one place that
touches pymunk's internals, its layout proved on the running pymunk before use."""
