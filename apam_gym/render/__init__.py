"""pygame-ce frames of a truss (imported only when a render mode is asked for)."""
