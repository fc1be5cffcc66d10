"""Simulation and validation: logs with known contacts.

Kinematic: :mod:`~kincontact.sim.objects` (grasped objects) and :mod:`~kincontact.sim.simulate` (exact
rolling contacts, sensor models). Physical (MuJoCo, ``kincontact[mujoco]``): :mod:`~kincontact.sim.mujoco_scene`
(the Allegro scene), :mod:`~kincontact.sim.drives` (how it moves), :mod:`~kincontact.sim.mujoco_sim` (the
simulation loop and its ground truth), :mod:`~kincontact.sim.metrics`, :mod:`~kincontact.sim.validation` (the
estimators against MuJoCo's contacts), :mod:`~kincontact.sim.reports` and :mod:`~kincontact.sim.matrix` (the
scenario matrix).
"""
