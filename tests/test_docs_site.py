"""The documentation site (docs/): it builds with every warning an error, every command gets
its page, and every public name of the package is in the API reference.

The site's pages for the API and the command line are generated at build time by the
extensions of docs/_ext/; the fast tests here call those extensions directly (no build)."""

import importlib
import importlib.util
import pkgutil
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("sphinx", reason="the docs extra is not installed: pip install '.[docs]'")

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _extension(name: str):
    """docs/_ext/NAME.py, imported as a module of its own."""
    spec = importlib.util.spec_from_file_location(f"_docs_ext_{name}", DOCS / "_ext" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # a dataclass looks its module up there
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def api_pages():
    return _extension("api_pages")


@pytest.fixture(scope="module")
def cli_pages():
    return _extension("cli_pages")


# -- the command line ------------------------------------------------------------------------
def test_every_command_gets_a_page_with_its_options_and_an_example(cli_pages, tmp_path):
    import argparse

    from underact.cli import ORDER, build_parser

    pages = cli_pages.write_pages(tmp_path)
    assert set(pages) == {*ORDER, "index"}
    index = pages["index"].read_text()
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name in ORDER:
        text = pages[name].read_text()
        assert f"underact {name}\n{'=' * len(f'underact {name}')}" in text
        assert f"<cli-{name}>" in index and f"   {name}\n" in index  # table and toctree
        for action in sub.choices[name]._actions:  # every option of the parser, in the table
            for option in action.option_strings:
                if option not in ("-h", "--help"):
                    assert f"``{option}" in text or f", {option}" in text, (name, option)
        assert f"$ {cli_pages.EXAMPLES[name]}" in text


def test_every_example_command_is_one_the_parser_takes(cli_pages):
    from underact.cli import ORDER, build_parser

    assert set(cli_pages.EXAMPLES) == set(ORDER)
    assert cli_pages.check_examples(build_parser()) == []
    for line in cli_pages.EXAMPLES.values():
        build_parser().parse_args(shlex.split(line)[1:])  # a refusal exits (SystemExit)


def test_the_example_check_sees_a_missing_or_broken_example(cli_pages, monkeypatch):
    from underact.cli import build_parser

    monkeypatch.delitem(cli_pages.EXAMPLES, "run")
    monkeypatch.setitem(cli_pages.EXAMPLES, "list", "underact list --no-such-option")
    problems = cli_pages.check_examples(build_parser())
    assert any("'run' has no example" in p for p in problems)
    assert any("refuses the example of 'list'" in p for p in problems)


# -- the API reference -----------------------------------------------------------------------
def _public_modules() -> list[str]:
    """The package's public modules, found here independently of the extension."""
    import underact

    out = ["underact"]
    for info in pkgutil.walk_packages(underact.__path__, "underact."):
        parts = info.name.split(".")
        if any(p.startswith(("_", "underact_kernel_")) for p in parts):
            continue
        if info.name.startswith("underact.cli."):
            continue
        out.append(info.name)
    return out


def _uncovered(api_pages, index, folder: Path) -> list[str]:
    """Every ``module.name`` of a public module's ``__all__`` that the API reference built
    from ``index`` does not cover: no page of its module, or that page does not name it
    (as an object of its own or as a link to the page that documents it)."""
    api_pages.write_pages(folder, index)
    missing = []
    for module in _public_modules():
        page = folder / "api" / f"{module}.rst"
        text = page.read_text() if page.exists() else ""
        if not text:
            missing.append(module)
        for name in getattr(importlib.import_module(module), "__all__", ()):
            home = index.home.get((module, name))
            if home is None:
                missing.append(f"{module}.{name}")
                continue
            rel = home[len(module) + 1:] if home.startswith(module + ".") else home
            if f"   {name}\n" not in text and f"   ~{rel}\n" not in text and f"<{home}>`" not in text:
                missing.append(f"{module}.{name}")
    return missing


def test_every_public_name_is_in_the_api_reference(api_pages, tmp_path):
    import underact

    modules = api_pages.public_modules()
    assert set(modules) == set(_public_modules())
    assert "underact.cli" in modules and not any(m.startswith("underact.cli.") for m in modules)
    index = api_pages.build_index()
    assert _uncovered(api_pages, index, tmp_path) == []
    for name in underact.__all__:  # the top-level names first of all
        assert ("underact", name) in index.home
    # each object has one page: the same object never documented twice
    homes = {}
    for (module, name), home in index.home.items():
        obj = getattr(importlib.import_module(module), name)
        if callable(obj):
            assert homes.setdefault(id(obj), home) == home, (module, name)


def test_the_check_sees_a_module_left_out(api_pages, tmp_path):
    modules = [m for m in api_pages.public_modules() if m != "underact.loops"]
    missing = _uncovered(api_pages, api_pages.build_index(modules), tmp_path)
    assert "underact.loops" in missing and "underact.loops.make_loop" in missing


# -- the build ---------------------------------------------------------------------------------
def _docs_packages_missing() -> list[str]:
    wanted = ("sphinx", "pydata_sphinx_theme", "myst_parser", "numpydoc", "sphinx_gallery")
    return [m for m in wanted if importlib.util.find_spec(m) is None]


@pytest.mark.slow
@pytest.mark.skipif(bool(_docs_packages_missing()), reason="the docs extra is not installed")
def test_the_site_builds_with_warnings_as_errors(tmp_path):
    """docs/ and examples/ copied into a temporary folder and built there (the generated
    pages and the gallery are written beside the sources, so the tree is left alone)."""
    generated = shutil.ignore_patterns("_build", "api", "cli", "auto_examples",
                                       "sg_execution_times.rst")
    shutil.copytree(DOCS, tmp_path / "docs", ignore=generated)
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    out = tmp_path / "html"
    start = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html",
                        "-d", str(tmp_path / "doctrees"), str(tmp_path / "docs"), str(out)],
                       capture_output=True, text=True, timeout=3600)
    took = time.perf_counter() - start
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-6000:]
    for page in ("index.html", "api.html", "cli/index.html", "cli/run.html",
                 "auto_examples/index.html", "auto_examples/custom_plant.html",
                 "api/generated/underact.simulation.simulate.simulate.html"):
        assert (out / page).is_file(), page
    # the gallery offers each example as a script and as a notebook
    downloads = {p.name for p in (out / "_downloads").rglob("*") if p.is_file()}
    assert {"custom_plant.py", "custom_plant.ipynb"} <= downloads
    print(f"built in {took:.0f} s")
