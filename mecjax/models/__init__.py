"""The two dynamic models of the robot, behind one interface.

* :mod:`mecjax.models.paper`: the paper's model, exact to the paper:
  ``M phi_ddot = Q`` in wheel space (3.26)-(3.30), no Coriolis terms.
* :mod:`mecjax.models.rigid`: the rigid-body model with the rolling
  constraints handled as nonholonomic; correct for any motion.

Each module has ``mass_matrix``, ``inverse_dynamics``, ``forward_dynamics``,
``body_acceleration``, ``generalized_forces`` and ``kinetic_energy`` with the same
signatures; :mod:`mecjax.dynamics` picks one with ``model=``.
"""

from . import paper, rigid

MODULES = {"paper": paper, "rigid": rigid}
