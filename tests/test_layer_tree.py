"""The layer tree and the shared name look-up."""

import pytest

from mlmg.errors import MlmgError
from mlmg.graph.layer_tree import LayerTree
from mlmg.names import NameIndex, close_matches


def test_tree_of_the_sample_layers(sample_graph):
    tree = sample_graph.tree
    names = [lg.name for lg in sample_graph.layers]
    root = names.index("Full-Body")
    upper = names.index("Upper-Body")
    arms = {names.index("Left-Arm"), names.index("Right-Arm")}
    assert tree.root == root
    assert set(tree.children[upper]) == arms
    assert tree.depth[root] == 0 and tree.depth[upper] == 1 and all(tree.depth[a] == 2 for a in arms)
    assert tree.descendants[root][0] == upper and set(tree.descendants[root][1:]) == arms
    assert list(tree.order)[0] == root
    assert tree.is_below(min(arms), root) and not tree.is_below(root, upper)


def test_tree_refuses_cycles_and_many_roots():
    with pytest.raises(MlmgError, match="cycle"):
        LayerTree.from_parents([-1, 2, 1])
    with pytest.raises(MlmgError, match="root"):
        LayerTree.from_parents([-1, -1])
    with pytest.raises(MlmgError, match="range"):
        LayerTree.from_parents([-1, 7])


def test_names_are_found_without_case_and_missed_with_hints():
    index = NameIndex(["walk_normal", "Bye_Happy", "guide_normal"], "clip")
    assert index.find("BYE_happy") == 1
    with pytest.raises(MlmgError, match=r"no clip named 'walk_normall'; did you mean walk_normal, guide_normal\?$"):
        index.find("walk_normall")
    assert close_matches("GUIDE_NORMAL", ["guide_normal", "walk"]) == ["guide_normal"]
