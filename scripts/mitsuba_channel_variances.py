"""How much noise one scattering adds per spectral channel: MIS against hero sampling.

A spectral path carries four wavelengths, and the phase function's distribution differs
between them. Whatever strategy draws the direction, channel ``c``'s estimate of any
integral ``int p_c(w) g(w) dw`` is ``weight_c g(w)``; its variance is the noise one
scattering event adds to that channel. :func:`channel_variances` measures it through the
plugin's own ``sample`` for ``g = 1`` (the weight alone: its mean is 1 in every channel)
and ``g = cos theta`` (the mean cosine), for each strategy of
:data:`~phasedb.mitsuba.plugin.SPECTRAL_SAMPLING`. docs/method.md quotes the numbers behind
the plugin's default.
"""

from __future__ import annotations

import numpy as np

from phasedb.mitsuba.checks import sample_angles

__all__ = ["channel_variances"]


def channel_variances(plugin: dict, wavelengths_nm, *, n: int = 1_000_000, seed: int = 0) -> dict:
    """Per-channel mean and variance of ``weight_c`` and ``weight_c cos theta``, per strategy.

    Call in a spectral variant with the plugin registered. ``plugin`` is the ``load_dict``
    dictionary without ``spectral_sampling``.

    Returns
    -------
    dict
        ``{strategy: {"weight_mean", "weight_var", "cos_mean", "cos_var": list of 4,
        "weight_max": float}}``, plus ``"wavelengths_nm"`` and ``"n"``.
    """
    rng = np.random.default_rng(seed)
    q, phi, s1 = rng.random(n), rng.random(n), rng.random(n)
    out = {"wavelengths_nm": [float(w) for w in wavelengths_nm], "n": int(n)}
    for strategy in ("mis", "hero"):
        theta, w, _ = sample_angles({**plugin, "spectral_sampling": strategy}, q, phi, s1,
                                    wavelengths_nm=wavelengths_nm)
        wc = w * np.cos(theta)[:, None]
        out[strategy] = {"weight_mean": w.mean(axis=0).tolist(),
                         "weight_var": w.var(axis=0, ddof=1).tolist(),
                         "cos_mean": wc.mean(axis=0).tolist(),
                         "cos_var": wc.var(axis=0, ddof=1).tolist(),
                         "weight_max": float(w.max())}
    return out
