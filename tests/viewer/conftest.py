"""Fixtures of the viewer tests: a served test map and one headless Chromium shared by a test module."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from rescuemap.viewer import MapLayer, ViewerServer, load_layer
from rescuemap.viewer.browser import headless_page

from .maps import noisy_layer, sample_layer, save_as_map

WIDTH, HEIGHT = 1000, 700


@pytest.fixture(scope="module")
def private_home(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """HOME, XDG_CONFIG_HOME, XDG_CACHE_HOME and MPLCONFIGDIR pointed at a temporary folder."""
    home = tmp_path_factory.mktemp("home")
    with pytest.MonkeyPatch.context() as mp:
        for key, sub in (("HOME", ""), ("XDG_CONFIG_HOME", "config"), ("XDG_CACHE_HOME", "cache"),
                         ("MPLCONFIGDIR", "mpl")):  # fmt: skip
            (home / sub).mkdir(exist_ok=True)
            mp.setenv(key, str(home / sub))
        yield home


@pytest.fixture(scope="module")
def map_files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The test map (Bayes) and its noisy copy (dumb) as real map files of the map store."""
    folder = tmp_path_factory.mktemp("maps")
    return save_as_map(sample_layer(), folder / "test.npz"), save_as_map(noisy_layer(), folder / "noisy.npz")


@pytest.fixture(scope="module")
def ref(map_files: tuple[Path, Path]) -> MapLayer:
    """The test map loaded from its file, as the CLI loads it."""
    return load_layer(map_files[0])


@pytest.fixture(scope="module")
def noisy(map_files: tuple[Path, Path]) -> MapLayer:
    """The noisy copy loaded from its file."""
    return load_layer(map_files[1])


@pytest.fixture(scope="module")
def server(ref: MapLayer) -> Iterator[ViewerServer]:
    """The test map served on an ephemeral port of 127.0.0.1."""
    with ViewerServer([ref]) as s:
        yield s


@pytest.fixture(scope="module")
def server2(ref: MapLayer, noisy: MapLayer) -> Iterator[ViewerServer]:
    """The test map and its noisy copy, served together."""
    with ViewerServer([ref, noisy]) as s:
        yield s


@pytest.fixture(scope="module")
def browser_page(private_home: Path) -> Iterator[Any]:
    """A Playwright page in headless Chromium, WIDTH x HEIGHT pixels."""
    with headless_page(WIDTH, HEIGHT) as page:
        yield page
