"""The two dynamic models of the robot, behind one interface.

* :mod:`mecjax.models.paper`: the paper's model, exact to the paper:
  ``M phi_ddot = Q`` in wheel space (3.26)-(3.30), no Coriolis terms.
* :mod:`mecjax.models.rigid`: the rigid-body model with the rolling
  constraints handled as nonholonomic; correct for any motion.

Each module has ``mass_matrix``, ``inverse_dynamics``, ``forward_dynamics``,
``body_acceleration``, ``generalized_forces`` and ``kinetic_energy`` with the same
signatures; :mod:`mecjax.dynamics` picks one with ``model=``.
"""

import equinox as eqx

from . import paper, rigid

MODULES = {"paper": paper, "rigid": rigid}


class AbstractModel(eqx.Module):
    """A model choice as an object; it equals (and hashes as) its string alias, which
    every ``model=`` argument also takes (the names are a contract)."""

    name = None

    def __eq__(self, other):
        return other == self.name if isinstance(other, str) else type(other) is type(self)

    def __hash__(self):
        return hash(self.name)


class Paper(AbstractModel):
    """The paper's model (``"paper"``): :mod:`mecjax.models.paper`, eqs. (3.26)-(3.30)."""

    name = "paper"


class Rigid(AbstractModel):
    """The rigid-body model (``"rigid"``): :mod:`mecjax.models.rigid`."""

    name = "rigid"



def name_of(model) -> str:
    """The string alias of a model choice (``Paper()`` -> ``"paper"``); strings pass unchanged."""
    return model.name if isinstance(model, AbstractModel) else model
