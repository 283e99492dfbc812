import rescuemap


def test_public_names_resolve() -> None:
    for name in rescuemap.__all__:
        assert getattr(rescuemap, name) is not None
    m = rescuemap.VoxelMap(0.05, rescuemap.Bayes(prior=0.5))
    assert len(m) == 0 and m.method == "bayes"


def test_unknown_name() -> None:
    import pytest

    with pytest.raises(AttributeError, match="no attribute"):
        _ = rescuemap.no_such_thing
