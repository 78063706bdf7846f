"""phasedb inside Mitsuba 3: the ``"phasedb"`` phase function over table sets.

Importable without Mitsuba: Mitsuba is imported only by the functions that need it, which
say in one line to install the ``[mitsuba]`` extra when it is missing.

- :func:`register` (:mod:`.plugin`): registers the phase function ``"phasedb"``;
- :mod:`.tables`: one material of a table set as the plugin's float32 arrays (numpy);
- :mod:`.variants`: importing Mitsuba and the LLVM guard (:func:`choose_variant`);
- :mod:`.checks`: Mitsuba's chi-square test of the plugin, its samples for other checks
  (scripts/mitsuba_channel_variances.py measures the noise per channel of MIS against
  hero-only sampling with them).
"""

from .plugin import PLUGIN_NAME, register
from .variants import choose_variant, import_mitsuba, llvm_ready

__all__ = ["PLUGIN_NAME", "register", "choose_variant", "import_mitsuba", "llvm_ready"]
