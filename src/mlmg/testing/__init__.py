"""What the tests and the benchmarks share, importable from both without path edits: made-up
inputs such as a game engine's rig built from a Bandai clip (:mod:`.game_rig`). No stage of mlmg
imports it (import-linter keeps it so)."""
