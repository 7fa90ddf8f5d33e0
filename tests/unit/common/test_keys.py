"""The key expressions: one id chunk each, the codecs and views they may name, and one vehicle's all."""

from __future__ import annotations

import pytest

from teleview.common import keys


def test_views_and_a_vehicles_whole_tree() -> None:
    assert keys.view("uav1") == "teleview/uav1/view/composite"
    assert [keys.view("uav1", v) for v in keys.VIEWS] == [
        "teleview/uav1/view/composite",
        "teleview/uav1/view/delayed",
    ]
    assert keys.everything("cell-2") == "teleview/cell-2/**"


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: keys.view("uav1", "raw"), "unknown view 'raw'"),
        (lambda: keys.camera("uav1", "ptz", "vp9"), "unknown codec 'vp9'"),
        (lambda: keys.view("uav/1"), "id 'uav/1'"),
        (lambda: keys.everything("*"), r"id '\*'"),
    ],
)
def test_a_bad_chunk_is_refused_by_name(make: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make()  # type: ignore[operator]
