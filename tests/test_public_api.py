"""The flat public API: every exported name resolves to the object of its defining module."""

import importlib
import subprocess
import sys

import pytest

import gpff_opt


@pytest.mark.parametrize("name", sorted(gpff_opt._EXPORTS))
def test_exported_name_is_the_defining_modules_object(name):
    module = importlib.import_module(gpff_opt._EXPORTS[name])
    assert getattr(gpff_opt, name) is getattr(module, name)


def test_unknown_name_raises_attribute_error():
    with pytest.raises(AttributeError, match="no_such_name"):
        gpff_opt.no_such_name  # noqa: B018


def test_import_is_light():
    # importing the package must not import the numerical stack (fast CLI start, lazy names)
    code = "import sys, gpff_opt; print(sorted(m for m in ('numpy', 'scipy', 'casadi', 'cvxpy') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_py_typed_marker_is_shipped():
    from importlib import resources

    assert resources.files("gpff_opt").joinpath("py.typed").is_file()


def test_cli_help_does_not_import_the_numerical_stack():
    # `gpff --help` builds every sub-command's parser; none of that may pull in numpy/scipy/casadi
    code = ("import sys; from gpff_opt.cli import build_parser; build_parser().format_help(); "
            "print(sorted(m for m in ('numpy', 'scipy', 'casadi', 'cvxpy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
