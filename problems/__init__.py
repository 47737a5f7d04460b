"""The catalogue of benchmark and teaching problems (``gpff list``), importable as ``gpff_opt.problems``.

The repository folder ``problems/`` is installed as the sub-package ``gpff_opt.problems`` (no
generic top-level ``problems`` module in site-packages). In a source checkout the same name works
(:mod:`gpff_opt._source_catalogue`), and the checkout's short name ``problems`` is an alias of it —
one copy of every module, whichever name imported it first. The catalogue itself (entries,
``load``, ``--param`` parsing) is :mod:`gpff_opt.problems.catalogue`.
"""

import sys as _sys

if __name__ != "gpff_opt.problems":  # a source checkout imported by its short name, before gpff_opt
    import importlib as _importlib

    import gpff_opt  # noqa: F401  (installs the source checkout's finder)

    _sys.modules[__name__] = _importlib.import_module("gpff_opt.problems")
else:
    from .catalogue import (CATALOGUE, DEFAULT_PROBLEM, Entry, configure, get_entry, load,  # noqa: F401
                            parse_params, run_options)
    from .catalogue import __all__  # noqa: F401
