"""The Gymnasium glue: the single env and the native vector env over the engine, and their
observation rows."""
