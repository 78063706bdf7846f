"""Helpers only the tests and scripts/ use, kept out of the installed package.

``hg_reference``: 50-digit mpmath references of HG's cdf, ppf and cosine (mpmath serves the
tests only). ``fuzz``: bit flips of the files phasedb writes, read back by phasedb's own
readers (tests/test_fuzz.py, tests/test_transport_files.py and scripts/fuzz_files.py).
``mcml_check``: MCML 1.2.2's shipped sample output, recorded, and phasedb's run beside it
(tests/test_mcml_sample.py and scripts/validate_mcml.py). ``scenes``: the two-material scene
the table-set tests build.
Tests import them as ``support.<module>`` (pytest puts tests/ on the path).
"""
