"""What the tests and the benchmarks share, importable from both without path edits: made-up
inputs such as a game engine's rig built from a Bandai clip (:mod:`.game_rig`), and harnesses
such as a served graph under load (:mod:`.server_load`, which needs the dev extras' httpx2). No
stage of mlmg imports it (import-linter keeps it so)."""
