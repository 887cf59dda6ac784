"""The planner as a library: :mod:`.planner` (``Planner.step``, called by a robot's own loop), :mod:`.task`
(the task and the loop settings), :mod:`.forecast` (the human forecast), :mod:`.step` (what a step returns)."""
