"""The foundation every layer stands on: small shared modules that import nothing above them.

``errors`` (:class:`PhaseDBError` and its children, each also the builtin a user catches),
``numerics`` (random generators, probabilities, angles without cancellation, the one reader
of numbers written as text, the checks of sizes and memory), ``distribution`` (the one
interface of every distribution over the polar angle, and its derived half), ``geometry``
(the cancellation-free geometry of scattered directions), ``jsonable`` (numpy to JSON) and
``cluster`` (dask clusters and where workers find the code). They import only numpy, the
standard library and each other; every subpackage may import them.
"""
