"""Export a plan to behaviour-tree engines (BehaviorTree.CPP v4, py_trees) and run it there."""
