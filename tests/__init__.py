"""The test suite, laid out as the package: tests/model/, tests/task/, tests/sim/,
tests/envs/, tests/integrations/, tests/render/, tests/reports/, and package-wide tests
(the wheel, the compiled cache, the golden trajectories) at the top. A package, so the
helpers import as ``tests.golden`` and ``tests.pymunk_substeps`` and ``python -m
tests.golden`` runs from the repository root."""
