"""The camera's painter groups found through the footprint grid are the ones a scan of every
obstacle for every tag finds (the first obstacle in arena order hosts a tag on its face)."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from world.arena import Arena, Box, Cylinder, Tag
from world.camera import _on_prism, _on_wall, _painter_groups

coord = st.floats(50.0, 950.0)
boxes = st.builds(Box, x=coord, y=coord, width=st.floats(5.0, 300.0),
                  depth=st.floats(5.0, 300.0), yaw=st.floats(-3.2, 3.2),
                  height=st.floats(10.0, 200.0), shade=st.just(120))
cylinders = st.builds(Cylinder, x=coord, y=coord, radius=st.floats(5.0, 150.0),
                      height=st.floats(10.0, 200.0), shade=st.just(90))


def _tags_on(arena_boxes: list[Box], picks: list[tuple[int, float, float]]) -> list[Tag]:
    """Tags on box faces (and nearby, just off them) so that hosting is exercised."""
    tags = []
    for j, (i, t, off) in enumerate(picks):
        if not arena_boxes:
            break
        b = arena_boxes[i % len(arena_boxes)]
        c = b.corners()
        a, e = c[j % 4], c[(j + 1) % 4]
        p = a + t * (e - a)
        tags.append(Tag(id=j % 30, x=float(p[0]) + off, y=float(p[1]), z=20.0, face_rad=0.0,
                        size=20.0))
    return tags


def _reference(arena: Arena) -> tuple[list[int], list[list[int]]]:
    """The scan the grid replaced: every tag against every obstacle, in arena order."""
    _, items = _painter_groups(Arena(arena.width, arena.height, arena.wall_height, (),
                                     arena.boxes, arena.cylinders, ()))
    hosted: list[list[int]] = [[] for _ in items]
    walls = []
    for tag in arena.tags:
        k = next((n for n, it in enumerate(items) if _on_prism(tag, it)), None)
        if k is not None:
            hosted[k].append(id(tag))
        elif _on_wall(tag, arena):
            walls.append(id(tag))
    return walls, hosted


@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(st.lists(boxes, max_size=12), st.lists(cylinders, max_size=4),
       st.lists(st.tuples(st.integers(0, 50), st.floats(0.0, 1.0),
                          st.sampled_from([0.0, 1.0, 2.9, 3.1, 40.0])), max_size=20))
def test_grid_hosts_tags_as_the_full_scan_does(bs: list[Box], cs: list[Cylinder],
                                               picks: list[tuple[int, float, float]]) -> None:
    arena = Arena(1000.0, 1000.0, 200.0, (), tuple(bs), tuple(cs), tuple(_tags_on(bs, picks)))
    wall_tags, items = _painter_groups(arena)
    walls, hosted = _reference(arena)
    assert [id(t) for t in wall_tags] == walls
    obstacles = [it for it in items if it.faces is not None]
    assert [[id(t) for t in it.tags] for it in obstacles] == hosted
