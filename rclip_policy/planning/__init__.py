"""Language-conditioned planning with the LIV reward: MPPI over the ground-truth kitchen simulator.

LIV's FrankaKitchen planning protocol (LIV section 5.5 / appendix F; ``docs/planning.md``): the reward is the
potential-based LIV reward towards the instruction, the planner is MPPI (trajopt's) with the simulator itself as
the dynamics model, and the search starts from a fixed open-loop warm start that brings the end-effector near the
task's object. Modules:

- ``config``: ``PlanConfig``, every setting with its default, and its checks;
- ``mppi``: the planner (pure numpy; takes a ``score(action_sequences) -> returns`` callable);
- ``sim``: save / restore the kitchen's simulator state and roll action sequences out from it;
- ``rewards``: the scores of sampled sequences: LIV potential (telescoped; last frames encoded in one batch),
  oracle (negative joint distance to the goal);
- ``warmstart``: the open-loop warm start from the scripted expert's first approach phase;
- ``heads``: the "LIV fine-tuned" head, trained on the task's demos as the kitchen pipeline does;
- ``episode``: one planned episode; ``run``: ``plan_kitchen`` (records, resume, run ids);
- ``parallel``: ``plan --workers N`` / ``--address``: one Ray task per (row, task, planner seed), the same records.
"""
