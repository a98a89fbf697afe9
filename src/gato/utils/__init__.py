"""Small helpers shared across subpackages: worker-process plumbing (:mod:`gato.utils.processes`),
headless figure writing (:mod:`gato.utils.plotting`) and the bad-setting check (:mod:`gato.utils.checks`)."""
