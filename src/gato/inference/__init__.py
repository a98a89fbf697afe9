"""What every consumer of a trained checkpoint shares (paper §2.4): loading it, and the left-padded batches
that deployment feeds the model. It sits below :mod:`gato.evaluate` (control rollouts) and :mod:`gato.vl`
(text generation), so both import it and neither imports the other for it.

Names are resolved lazily, so that importing the package (and every ``--help``) does not import torch.
"""

from gato.utils.lazy import lazy_exports

_EXPORTS = {
    "DEFAULT_MAX_CONTEXT": "gato.inference.checkpoint",
    "Pretrained": "gato.inference.checkpoint",
    "default_max_context": "gato.inference.checkpoint",
    "load_pretrained": "gato.inference.checkpoint",
    "resolve_checkpoint": "gato.inference.checkpoint",
    "left_padded_batch": "gato.inference.batch",
    "padding": "gato.inference.batch",
    "token_batch": "gato.inference.batch",
}
__all__ = sorted(_EXPORTS)

__getattr__ = lazy_exports(__name__, _EXPORTS)
