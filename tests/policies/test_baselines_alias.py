"""``undulating_marl.baselines``, the package's former name, kept until 1.0: it still
imports, as the very same modules, and says once, at the user's line, what to import."""

import importlib
import sys
import warnings

import pytest

ALIAS = "undulating_marl.baselines"


@pytest.fixture
def unimported_alias():
    """The alias as if this process had never imported it (and back as it was after)."""
    def pop():
        return {k: sys.modules.pop(k) for k in list(sys.modules) if k == ALIAS or k.startswith(ALIAS + ".")}

    saved = pop()
    yield
    pop()
    sys.modules.update(saved)


def test_the_former_name_imports_the_same_modules_with_a_futurewarning_at_the_users_line(unimported_alias):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        from undulating_marl.baselines.safe import safe_control
        line = sys._getframe().f_lineno - 1
    assert [w.category for w in caught] == [FutureWarning]
    message = str(caught[0].message)
    assert "goes in 1.0" in message and "import undulating_marl.policies" in message
    assert (caught[0].filename, caught[0].lineno) == (__file__, line)

    import undulating_marl.policies as new

    assert safe_control is new.safe.safe_control
    old = sys.modules[ALIAS]
    for name in ("controller", "policies", "registry", "safe"):
        assert importlib.import_module(f"{ALIAS}.{name}") is getattr(new, name) is getattr(old, name)
    from undulating_marl.baselines.controller import CONTROLLER_VARIANTS, controller_variant
    from undulating_marl.baselines.policies import ScriptedPolicy

    assert CONTROLLER_VARIANTS is new.CONTROLLER_VARIANTS and ScriptedPolicy is new.ScriptedPolicy
    assert controller_variant("safe") is new.controller_variant("safe")
