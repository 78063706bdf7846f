"""Validation: everything that measures phasedb against references and reports it.

Experiments: ``goniometer`` (the virtual goniometer and Monte Carlo noise floors),
``experiments`` (the published experiments), ``hg_accuracy`` (HG sampler accuracy against
``hg_exact``, 50-digit references of HG's angle and cosine from the standard library),
``tradeoff`` (speed against error of the table samplers), ``transport_check`` (the
transport against adding-doubling and van de Hulst), ``families_report`` (the analytic
families fitted to every profile), ``multiple_scattering`` (the deconvolved
single-scattering profiles), ``compression`` (dense data stored as models) and ``phantom/`` (the phantom sheets: transport tallies, Mitsuba renders, their figures).
Around them: ``timing`` (the best of interleaved rounds, shared with the benchmarks),
``figures`` and ``markdown`` (plots and tables), and ``report`` (the report that puts the
experiments together). The benchmarks behind ``phasedb bench`` have their own home, :mod:`phasedb.bench`;
helpers only the tests and scripts use (mpmath references, the bit-flip fuzzer, MCML's
recorded sample output) live in tests/support/.

It is the top library layer: it may import every layer below. The benchmarks and the CLI
import it, and the package root re-exports ``Goniometer`` and ``noise_floor`` from
``goniometer``; nothing below imports it.
"""
