"""A design for the rig itself: the controller as self-contained C99, and its proof.

- :func:`export_c` (:mod:`.rig`): the controller of the rig loop for one plant entry as a
  header, a source and a software-in-the-loop driver; every function in them is the C
  translation (:mod:`.translate`) of a hook the engine compiles;
- :func:`compile_export` and :func:`run_sil` (:mod:`.sil`): the driver compiled, and the
  compiled controller, in its own process, driving the library's simulation of the rig;
- :func:`compare_with_engine` and :func:`sil_outcomes` (:mod:`.verify`): the C against the
  library's compiled law on the engine's recorded readings, and software in the loop
  against the engine's rig loop on the nominal and on sampled rigs.

``underact export`` is the command; docs/deploy.md the guide to carrying the result to a rig.
"""

from .rig import CExport, ExportParts, export_c, export_parts
from .sil import SilRun, compile_export, run_sil
from .translate import CModule, Unsupported
from .verify import compare_with_engine, dry_run, replay, sil_outcomes

__all__ = ["export_c", "export_parts", "CExport", "ExportParts", "compile_export", "run_sil",
           "SilRun", "compare_with_engine", "sil_outcomes", "replay", "dry_run", "CModule", "Unsupported"]
