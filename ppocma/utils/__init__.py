"""Small helpers the algorithm and the infrastructure share: atomic file writes and OS errors in
words (:mod:`~ppocma.utils.fileio`), command-line argument types with their limits
(:mod:`~ppocma.utils.argtypes`), and the fingerprint of the floating-point kernels
(:mod:`~ppocma.utils.numerics`).  Nothing here knows about PPO."""
