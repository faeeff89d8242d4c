"""Motions learned from demonstrations: demonstrations read and checked
(:mod:`~drake_pbds.learning.demonstrations`), a Gaussian mixture over
positions (:mod:`~drake_pbds.learning.gmm`), the LPV-DS fit with its
Lyapunov certificate and the model file (:mod:`~drake_pbds.learning.lpv_fit`),
and the LASA benchmark's measures (:mod:`~drake_pbds.learning.evaluation`).
The field itself, and the leaf task that follows it, are the library's
(:class:`drake_pbds.core.LpvDs`, :class:`drake_pbds.core.LearnedDs`)."""
