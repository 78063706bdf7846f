"""Across wavelength: the PCA model of a tissue's profiles and its validation.

``pca`` holds the :class:`SpectralPCA` estimator (scikit-learn contract) and its
representations, ``interpolate`` the one wavelength interpolation of arrays that the model, the
database and the table sets share, ``crossval`` the leave-one-wavelength-out framework with its
baselines (direct interpolation, nearest, HG with interpolated g), ``smooth_scores`` the
choice of a model's scores' spline knots with error control on the stored profiles, ``mie``
the Mie generator of dense synthetic profiles (``mie_suspension`` its distribution) and
``mie_datasets`` the dense Mie datasets written and cached as build inputs. It may import the foundation, :mod:`phasedb.measured`
and :mod:`phasedb.phase`, nothing above.
"""
