"""The planner as a library: :mod:`.planner` (``Planner.step``, called by a robot's own loop), :mod:`.task`
(the task and the loop settings), :mod:`.forecast` (the human forecast), :mod:`.step` (what a step returns),
:mod:`.outcome` (what a step did, a solved plan the safety filter cut short included), :mod:`.held_plan` (the plan
executed between steps), :mod:`.inputs` (the step's arguments, checked like sensor data)."""
