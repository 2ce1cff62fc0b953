"""Every public member of a module that declares ``__all__`` has a docstring."""

import importlib
import inspect
import pkgutil

import underact


def _missing_docstrings() -> list[str]:
    """Public functions, classes, methods and properties without a docstring.

    Walks the package's own modules (the kernels generated in the cache,
    ``underact_kernel_*``, are not among them) and checks the names in each ``__all__``
    that the module itself defines.
    """
    missing = []
    for info in pkgutil.walk_packages(underact.__path__, "underact."):
        mod = importlib.import_module(info.name)
        names = getattr(mod, "__all__", None)
        if names is None:
            continue
        for n in names:
            obj = getattr(mod, n, None)
            if obj is None or getattr(obj, "__module__", mod.__name__) != mod.__name__:
                continue
            if inspect.isclass(obj):
                if not obj.__doc__:
                    missing.append(f"{mod.__name__}.{n}")
                for an, a in vars(obj).items():
                    if an.startswith("_"):
                        continue
                    f = a.fget if isinstance(a, property) else getattr(a, "__func__", a)
                    if (callable(f) or isinstance(a, property)) \
                            and not getattr(f, "__doc__", None):
                        missing.append(f"{mod.__name__}.{n}.{an}")
            elif inspect.isfunction(obj) and not obj.__doc__:
                missing.append(f"{mod.__name__}.{n}")
    return missing


def test_public_members_have_docstrings():
    missing = _missing_docstrings()
    assert not missing, f"{len(missing)} public members lack a docstring:\n" + "\n".join(missing)


def test_no_generated_kernel_module_is_walked():
    names = [info.name for info in pkgutil.walk_packages(underact.__path__, "underact.")]
    assert names and not any("underact_kernel_" in n for n in names)
