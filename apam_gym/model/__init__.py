"""The paper's APAM model, the membrane BVP, pneumatics, member tables and statics: pure
numpy, scipy and numba (no pymunk, no gymnasium)."""
