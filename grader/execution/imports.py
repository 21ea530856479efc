"""What the grader process need not import: optional packages that cost seconds and do nothing here.

nbformat imports jsonschema, and jsonschema imports `rfc3987_syntax` whenever it is installed (a
dependency of jupyterlab's jupyter-events, so it often is) to offer an "iri" format check: it builds
a Lark Earley grammar at import, 2.3 CPU seconds, before the grader can even start a kernel.
nbformat never checks formats (and no notebook schema declares "iri"), so the grader's process
marks the module as absent, and jsonschema goes without that one check. The same for the other
optional packages jsonschema imports only to check formats (isoduration imports arrow: 0.08 s;
rfc3986_validator 0.04 s; 0.13 s in all before every grading's kernel could start). The kernels are
unaffected: they are other processes and never import jsonschema.
"""

from __future__ import annotations

import sys

# jsonschema's optional format checkers (jsonschema/_format.py): nothing here checks a format
SKIPPED = (
    "rfc3987_syntax",
    "rfc3987",
    "rfc3986_validator",
    "rfc3339_validator",
    "isoduration",
    "fqdn",
    "idna",
    "webcolors",
    "jsonpointer",
    "uri_template",
)


def skip_slow_optional_imports() -> None:
    """Make `import rfc3987_syntax` fail fast in this process, unless something imported it already
    (then nothing changes)."""
    for name in SKIPPED:
        sys.modules.setdefault(name, None)  # None in sys.modules: "not installed"
