"""Exploration noise for the ADP outer loop: a sum of sines (paper eq. 70)."""

from __future__ import annotations

from typing import Any

import numpy as np

from .block import Function
from .errors import BlockError
from .validation import finite_parameter, nonnegative_scalar, positive_integer

__all__ = ["ExplorationNoise"]

_AMPLITUDE = "a size; a sign or a shift goes in the phases"


class ExplorationNoise(Function):
    """A sum of sines per channel, the exploration signal ``phi`` of paper eq. (70).

    ::

        phi_i(t) = sum_k  a_k sin(w_k t + phase_ik),   k = 1 .. terms

    With the defaults, ``a_k = amplitude / k`` and ``w_k = k`` rad/s, this is
    the paper's ``phi = sum_{w=1..8} (0.04 / w) sin(w t)`` on every channel.
    It is the ``phi`` of the behaviour policy ``u = -K0 xi + phi`` with which
    the ADP learner collects its data.

    Parameters
    ----------
    n : int, optional
        Number of channels (joints); the output has shape ``(n,)``.  Default 1.
    amplitude : float, optional
        ``a`` in ``a_k = a / k`` (default 0.04, the paper's); ignored when
        ``amplitudes`` is given.
    terms : int, optional
        Number of sines (default 8); ignored when ``frequencies`` or
        ``amplitudes`` is given.
    frequencies : array_like, optional
        ``w_k`` [rad/s], one per term (default ``1, 2, ..., terms``).
    amplitudes : array_like, optional
        ``a_k``, one per term (default ``amplitude / k``).
    phases : array_like, optional
        ``phase_ik`` [rad]: a scalar, one per term ``(terms,)`` or one per
        channel and term ``(n, terms)``.  Default 0 (all channels equal).
        Different phases per channel decorrelate the joints' excitation,
        which a coupled (``m = 2 n``) learner needs.
    name : str, optional
        Block name.

    Notes
    -----
    Output ``phi`` [N m], shape ``(n,)``.  The input ``stop`` (scalar,
    default 0) switches the noise off while it is 1: wire
    ``ADPLearner.learned`` to it, and the exploration ends when the learned
    gain takes over (Algorithm 1, step 4: ``u = -K xi`` without noise).
    The parameters are ``frequencies`` ``(terms,)``, ``amplitudes`` ``(terms,)``
    and ``phases`` ``(n, terms)``.  The sum is written with ``xp``, so the
    block is traceable.

    Raises
    ------
    BlockError
        A non-positive ``n`` or ``terms``, negative or non-finite
        frequencies or amplitudes (an amplitude is a size: ``-a sin(w t)`` is
        ``a sin(w t + pi)``, give the phase), no terms, amplitudes of another
        length than the frequencies, or phases that do not broadcast to
        ``(n, terms)``.

    Examples
    --------
    >>> import numpy as np
    >>> from admittance.blocks import evaluate_block
    >>> from admittance.blocks.exploration import ExplorationNoise
    >>> phi = ExplorationNoise()                       # paper eq. (70)
    >>> t = 0.3
    >>> value = evaluate_block(phi, t=t)["phi"]
    >>> reference = sum(0.04 / w * np.sin(w * t) for w in range(1, 9))
    >>> value.shape, bool(abs(value[0] - reference) < 1e-15)
    ((1,), True)
    >>> two = ExplorationNoise(2, phases=[[0.0] * 8, [np.pi / 2] * 8])
    >>> evaluate_block(two, t=0.0)["phi"].round(6)      # second channel: sum of cosines
    array([0.      , 0.108714])
    >>> evaluate_block(two, t=0.0, inputs={"stop": 1.0})["phi"]
    array([0., 0.])
    """

    def __init__(self, n: int = 1, amplitude: float = 0.04, terms: int = 8, *,
                 frequencies: Any = None, amplitudes: Any = None, phases: Any = 0.0,
                 name: str | None = None):
        super().__init__(name)
        block = self.name
        n = positive_integer(n, "n", block, reason="the number of channels")
        if frequencies is None and amplitudes is None:
            terms = positive_integer(terms, "terms", block, reason="the number of sines")
        if frequencies is None:
            count = terms if amplitudes is None else np.size(amplitudes)
            freq = np.arange(1.0, count + 1.0)
        else:
            freq = finite_parameter(frequencies, "frequencies", block).reshape(-1)
            if freq.size == 0 or np.any(freq < 0):
                raise BlockError(f"parameter 'frequencies' must be a non-empty vector of "
                                 f"frequencies >= 0 [rad/s], got {freq}", block=block)
        if amplitudes is None:
            amp = nonnegative_scalar(amplitude, "amplitude", block, reason=_AMPLITUDE) \
                / np.arange(1.0, freq.size + 1)
        else:
            amp = finite_parameter(amplitudes, "amplitudes", block).reshape(-1)
            if amp.size == 0 or np.any(amp < 0):
                raise BlockError(f"parameter 'amplitudes' must be a non-empty vector of "
                                 f"amplitudes >= 0 ({_AMPLITUDE}), got {amp}", block=block)
            if amp.size != freq.size:
                raise BlockError(f"parameter 'amplitudes' has {amp.size} entries but there "
                                 f"are {freq.size} frequencies", block=block)
        ph = finite_parameter(phases, "phases", block)
        try:
            ph = np.broadcast_to(ph, (n, freq.size)).copy()
        except ValueError:
            raise BlockError(f"parameter 'phases' has shape {ph.shape}; give a scalar, "
                             f"({freq.size},) or ({n}, {freq.size})", block=block) from None
        self.add_input("stop", (), default=0.0,
                       description="1 switches the noise off (e.g. ADPLearner.learned)")
        self.add_output("phi", n, unit="N m", description="exploration noise")
        self.add_parameter("frequencies", freq)
        self.add_parameter("amplitudes", amp)
        self.add_parameter("phases", ph)

    def output(self, t, u, p, xp):
        # (n, terms) sines weighted by the amplitudes, summed over the terms; the
        # frequencies are broadcast to the phases' (n, terms) first, because
        # CasADi does not broadcast a vector against a matrix as numpy does
        w = np.broadcast_to(p.frequencies, np.shape(p.phases))
        return (1.0 - u[0]) * (xp.sin(w * t + p.phases) @ p.amplitudes)
