"""The distributions over the scattering angle, with their one shared interface.

``hg`` holds the exact Henyey-Greenstein and two-term HG phase functions; ``hg_mixtures``
(modified HG, isotropic + HG), ``gegenbauer`` and ``fournier_forand`` the other analytic
families, registered by name in ``families``, with ``inverse`` the numerical quantile the
families without a closed-form inverse share and ``moments`` their g, gamma and delta;
``fit`` fits HG and every family to a measured profile, ``table`` the inverse-CDF look-up tables built from a profile or any
distribution, ``packing`` flattens any of them into arrays, and ``kernels`` holds the compiled
(numba) loops they share, loaded through ``compiled`` (the families' polar steps in
``family_kernels``). The numpy geometry of directions, the
compiled loops' reference, is the foundation's :mod:`phasedb.foundation.geometry`. It may import the
foundation and :mod:`phasedb.measured` (a table is built from a
:class:`~phasedb.measured.profile.Profile`), nothing above.
"""
