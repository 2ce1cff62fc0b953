"""The kernel cache (scalar path only: nothing here compiles a kernel): what the key reaches,
that an edit outside it keeps every kernel and an edit inside it renames them, eviction by
least recent use, and ``underact cache``."""

import os
import time

import pytest

import underact.cli  # noqa: F401  (imported, so that "not reached" is a claim about imports)
from underact.controllers import finite_time
from underact.errors import ConfigError
from underact.simulation import cache, kernel


def _law_hooks():
    return {"CTRL_LAW": finite_time._law, "CTRL_CHECK": finite_time._check}


def test_the_key_reaches_the_hooks_helpers_and_not_the_studies():
    r = cache.reach(["underact.controllers.finite_time"])
    # the law calls the RBF network and the powers; parts defines the hook decorator
    for m in ("underact.controllers.finite_time", "underact.networks.rbf", "underact.powers",
              "underact.parts"):
        assert m in r
    for m in ("underact.cli", "underact.analysis.montecarlo", "underact.plotting",
              "underact.bench"):
        assert m not in r


def test_a_re_export_leads_to_the_defining_module(tmp_path):
    # underact/__init__ re-exports RBFNetwork from networks/rbf.py: importing it from the
    # package reaches that module, not every module the package's __init__ imports
    got = cache._imported("underact.networks")
    assert "underact.networks.rbf" in got
    assert "underact.cli" not in cache.reach(["underact.networks"])


def _with_digest(monkeypatch, module, value):
    path = os.path.realpath(__import__(module, fromlist=["_"]).__file__)
    digests = dict(cache._DIGESTS)
    monkeypatch.setattr(cache, "_DIGESTS", digests)
    digests[path] = value
    for p in list(digests):  # the same file under the path the module reports
        if os.path.realpath(p) == path:
            digests[p] = value
    monkeypatch.setattr(cache, "_REACH", {})


def test_an_edit_of_the_cli_keeps_the_key_and_an_edit_of_a_helper_renames_it(monkeypatch):
    k0 = kernel._kernel_key("src", _law_hooks())
    with monkeypatch.context() as m:
        _with_digest(m, "underact.cli", "edited")
        assert kernel._kernel_key("src", _law_hooks()) == k0
    with monkeypatch.context() as m:
        _with_digest(m, "underact.networks.rbf", "edited")
        assert kernel._kernel_key("src", _law_hooks()) != k0
    with monkeypatch.context() as m:  # the kernel factory's own source is reached too
        _with_digest(m, "underact.simulation.lanes", "edited")
        assert kernel._kernel_key("src", _law_hooks()) != k0
    assert kernel._kernel_key("src", _law_hooks(), " lanes 4") != k0
    assert kernel._kernel_key("src2", _law_hooks()) != k0


def _entry(d, name, size, age_s):
    f = d / f"{name}.py"
    f.write_bytes(b"x" * size)
    pc = d / "__pycache__"
    pc.mkdir(exist_ok=True)
    g = pc / f"{name}.run_batch-1.py311.nbi"
    g.write_bytes(b"y" * size)
    t = time.time() - age_s
    for p in (f, g):
        os.utime(p, (t, t))


def test_entries_group_a_kernel_with_numbas_files_and_evict_the_oldest_first(tmp_path):
    _entry(tmp_path, "k_aaa", 1000, 3600)
    _entry(tmp_path, "kl_bbb", 1000, 1800)
    _entry(tmp_path, "k_ccc", 1000, 5)  # used seconds ago: never evicted
    (tmp_path / "sys_ddd.py").write_bytes(b"z" * 500)
    (tmp_path / "sysmeta_ddd.json").write_bytes(b"{}")
    os.utime(tmp_path / "sys_ddd.py", (time.time() - 7200,) * 2)
    os.utime(tmp_path / "sysmeta_ddd.json", (time.time() - 7200,) * 2)
    es = cache.entries(tmp_path)
    assert [e.name for e in es] == ["sys_ddd", "k_aaa", "kl_bbb", "k_ccc"]
    assert [len(e.files) for e in es] == [2, 2, 2, 2]
    assert sum(e.size for e in es) == 6502
    removed = cache.evict(limit=2500, directory=tmp_path)
    assert removed == ["sys_ddd", "k_aaa", "kl_bbb"]
    assert [e.name for e in cache.entries(tmp_path)] == ["k_ccc"]
    assert cache.evict(limit=0, directory=tmp_path) == []  # the recent one stays


def test_clear_and_the_limits_bad_values(tmp_path, monkeypatch):
    _entry(tmp_path, "k_aaa", 100, 10)
    assert cache.clear_cache(tmp_path) == (1, 200)
    assert cache.entries(tmp_path) == []
    for bad in ("-1", "0", "nan", "lots", "inf"):
        monkeypatch.setenv("UNDERACT_CACHE_MAX_MB", bad)
        with pytest.raises(ConfigError, match="UNDERACT_CACHE_MAX_MB"):
            cache.max_bytes()
    monkeypatch.setenv("UNDERACT_CACHE_MAX_MB", "2.5")
    assert cache.max_bytes() == 2.5e6


def test_the_cache_command(tmp_path, monkeypatch, capsys):
    from underact.cli import main

    monkeypatch.setenv("UNDERACT_CACHE_DIR", str(tmp_path))
    (tmp_path / "kernels").mkdir()
    _entry(tmp_path / "kernels", "kl_aaa", 2_000_000, 10)
    assert main(["cache"]) == 0
    out = capsys.readouterr().out
    assert "1 entries, 4.0 MB" in out and "lane kernels: 1, 4.0 MB" in out
    assert main(["cache", "--clear"]) == 0
    assert "removed 1 entries, 4.0 MB" in capsys.readouterr().out
    assert cache.entries(tmp_path / "kernels") == []
