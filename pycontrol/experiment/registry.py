"""The controller registry: every controller a scenario can compare, in one place.

Each entry (:class:`ControllerKind`) says the scenario key, the report label, whether it
is one of the paper's, what network it needs (:class:`NetworkRecipe`: trained on the plant
by the training stage, :mod:`pycontrol.experiment.stages`) and how it is built from the
nominal model and that network. The scenario schema, the runner, ``table1`` and the CLI
all read this table.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable

from pycontrol.control import controllers as ctl
from pycontrol.errors import did_you_mean


@dataclass(frozen=True)
class NetworkRecipe:
    """What network a learned controller uses and how it is trained.

    Attributes
    ----------
    form : ``"paper"``, the Gaussian network of eq. 16 (:mod:`pycontrol.learning.network`,
        the fields below say which); ``"identified"``, the nominal model with its parameters
        identified (:mod:`pycontrol.learning.identify`); or ``"gated"``, that model plus the
        gated residual network (:mod:`pycontrol.learning.grounded`; the fields below do not
        apply to these two).
    friction : FC network (friction input, 5 inputs, 10 units) or NFC (4 inputs, 8 units).
    residual : the network learns the nominal inverse's residual, starting from zero output.
    exact_sign : the friction input uses the paper's exact ``sgn`` (the plant's Coulomb
        friction is smooth; the fit drops the patterns below 5 v_fric, where the two differ).
    parameterization : the fit's parameterization (None: the fit method's default; see
        :func:`pycontrol.learning.training.fit`).
    trained : False for the appendix initialization as it is (no training).
    """

    form: str = "paper"
    friction: bool = True
    residual: bool = False
    exact_sign: bool = False
    parameterization: str | None = None
    trained: bool = True

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def artifact(self) -> type:
        """The artifact class the training gives (what a saved file of it must be)."""
        from pycontrol.learning.identify import IdentifiedModel
        from pycontrol.learning.network import GaussianNetwork
        from pycontrol.learning.residual import GatedResidualNetwork

        return {"gated": GatedResidualNetwork, "identified": IdentifiedModel}.get(self.form, GaussianNetwork)


@dataclass(frozen=True)
class ControllerKind:
    """One controller of the registry.

    Attributes
    ----------
    name : the scenario key (``controllers.compare``).
    label : the name reports print.
    paper : one of the paper's controllers (compared by default).
    network : the network it needs, or None for a model-based controller.
    build : ``(nominal model, artifact or None) -> Controller``: the artifact is the
        trained network, or the ILC command table (itself a controller).
    repeats : it learns by repeating the test motion on the plant (ILC): the runner runs
        its trials (:mod:`pycontrol.control.ilc`) and ``build`` gets their command table.
    """

    name: str
    label: str
    paper: bool
    network: NetworkRecipe | None
    build: Callable
    repeats: bool = False

    @property
    def learned(self) -> bool:
        return self.network is not None


def _model_based(cls):
    return lambda model, network: cls(model)


def _network(cls, label):
    return lambda model, network: cls(network, label=label)


def _gnn(model, network):
    """``gnn``'s controller, labelled by what its held-out decisions kept: the correction on
    its model, or the model alone (identified, or nominal when the identification was not
    kept)."""
    if network.corrects:
        return ctl.GatedResidualGnn(network)
    base = "identified model" if "identification" in network.metadata else "nominal model (identification not kept)"
    return ctl.NominalInverse(network.nominal, label=f"GNN: {base}, no correction")


def _kinds() -> dict[str, ControllerKind]:
    rows = [
        ("taught", "taught data", True, None, lambda model, network: ctl.TaughtData()),
        ("mtd", "MTD", True, None, _model_based(ctl.ModifiedTaughtData)),
        ("nominal", "nominal inverse", True, None, _model_based(ctl.NominalInverse)),
        ("gnn_untrained", "GNN untrained", True, NetworkRecipe(trained=False), None),
        ("gnn_nfc", "GNN-NFC", True, NetworkRecipe(friction=False), None),
        ("gnn_fc", "GNN-FC", True, NetworkRecipe(), None),
        ("gnn_residual", "nominal + GNN residual", False, NetworkRecipe(residual=True), None),
        ("gnn_fc_exact_sgn", "GNN-FC, exact sgn in the friction input", False, NetworkRecipe(exact_sign=True),
         None),
        ("gnn_fc_cholesky", "GNN-FC, all parameters at once (Cholesky)", False,
         NetworkRecipe(parameterization="cholesky"), None),
        ("identified", "identified model", False, NetworkRecipe(form="identified"),
         lambda model, identified: ctl.NominalInverse(identified.model, label="identified model")),
        ("gnn", "GNN, gated residual (default)", False, NetworkRecipe(form="gated"), _gnn),
    ]
    out = {}
    for name, label, paper, recipe, build in rows:
        if build is None:
            build = _network(ctl.ResidualGnn if recipe.residual else ctl.GnnController, label)
        out[name] = ControllerKind(name=name, label=label, paper=paper, network=recipe, build=build)
    out["ilc"] = ControllerKind(name="ilc", label="ILC on the test motion (norm-optimal)", paper=False, network=None,
                                build=lambda model, table: table, repeats=True)
    return out


#: Scenario key -> :class:`ControllerKind`, the paper's first.
REGISTRY: dict[str, ControllerKind] = _kinds()
#: The paper's controllers (a scenario's default comparison).
PAPER = tuple(k for k, kind in REGISTRY.items() if kind.paper)
#: The learned variants beyond the paper (``table1`` adds them to its cases).
VARIANTS = tuple(k for k, kind in REGISTRY.items() if not kind.paper and kind.learned)
#: The project's default learned controller.
DEFAULT_LEARNED = "gnn"


def kind(name: str) -> ControllerKind:
    """The registry entry ``name``; KeyError names the known ones."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown controller {name!r}{did_you_mean(name, REGISTRY)}; known: {', '.join(REGISTRY)}") \
            from None


def label(name: str) -> str:
    """The report label of controller ``name``."""
    return kind(name).label
