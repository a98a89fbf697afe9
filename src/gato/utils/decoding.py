"""Names of the greedy decodes of a continuous action dimension (:func:`gato.inference.sampling.sample_restricted`).

Torch-free, so the command line can offer them without importing torch.
"""

DECODES = ("mode", "median", "mean")
"""``mode``: the argmax bin (the literal greedy reading); ``median``: the first bin whose cumulative probability
reaches 1/2 (``gato eval``'s default); ``mean``: the bin nearest the expected bin index."""
