"""Deployment and evaluation (paper §2.4, §4.1, appendix G): the prompted policy with a KV cache, batched
rollouts in isolated workers (processes or Ray actors), expert-normalized scores and figure 5.

Names are resolved lazily: :mod:`gato.evaluate.config` (and so ``gato eval --help``) never imports torch.
"""

from gato.utils.lazy import lazy_exports

_EXPORTS = {
    "BatchedPolicy": "gato.evaluate.policy",
    "GatoPolicy": "gato.evaluate.policy",
    "TaskContext": "gato.evaluate.policy",
    "bootstrap_ci": "gato.evaluate.report",
    "iqm": "gato.evaluate.report",
    "normalized_score": "gato.evaluate.report",
    "threshold_counts": "gato.evaluate.report",
    "EpisodeResult": "gato.evaluate.runner",
    "EvalTask": "gato.evaluate.runner",
    "evaluate_policy": "gato.evaluate.runner",
    "run_rollouts": "gato.evaluate.runner",
    "sample_restricted": "gato.inference.sampling",
}
__all__ = sorted(_EXPORTS)

__getattr__ = lazy_exports(__name__, _EXPORTS)
