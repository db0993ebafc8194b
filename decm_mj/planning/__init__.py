"""Trajectory planning: the casadi/Ipopt planner, the plan cache and the references a flight
tracks (docs/planner.md)."""

#: How a flight's reference is made from its plan (``--reference``): ``consistent`` (the plan
#: re-integrated on the controller's model, :mod:`decm_mj.planning.consistent`) or ``plan``
#: (the collocation interpolant held at the goal,
#: :func:`decm_mj.planning.reference.held_at_goal`). Here so the command line's parser needs
#: no numerical module.
REFERENCE_KINDS = ("consistent", "plan")
