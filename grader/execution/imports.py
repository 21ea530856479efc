"""What the grader process need not import: optional packages that cost seconds and do nothing here.

nbformat imports jsonschema, and jsonschema imports `rfc3987_syntax` whenever it is installed (a
dependency of jupyterlab's jupyter-events, so it often is) to offer an "iri" format check: it builds
a Lark Earley grammar at import, 2.3 CPU seconds, before the grader can even start a kernel.
nbformat never checks formats (and no notebook schema declares "iri"), so the grader's process
marks the module as absent, and jsonschema goes without that one check. The kernels are unaffected:
they are other processes and never import jsonschema.
"""

from __future__ import annotations

import sys

SKIPPED = ("rfc3987_syntax",)


def skip_slow_optional_imports() -> None:
    """Make `import rfc3987_syntax` fail fast in this process, unless something imported it already
    (then nothing changes)."""
    for name in SKIPPED:
        sys.modules.setdefault(name, None)  # None in sys.modules: "not installed"
