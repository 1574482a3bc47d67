"""The physics core over pymunk: the engine that steps 1 or N trusses, its compiled
kernels, pymunk's internals (chipmunk/), and the independent reference integrator. No
gymnasium."""
