"""Exception types of the toolkit: one per layer, each carrying a message that names
what is wrong and where."""


class ContourError(Exception):
    """Base class of every error the toolkit raises on purpose."""


class ModelError(ContourError):
    """The Modelica source cannot be turned into an explicit ODE."""


class PlantError(ContourError):
    """The plant FMU refused a call: bad parameter, non-finite input, solver failure.

    The message is the FMU's own logged message (or the driver's), verbatim.
    """


def did_you_mean(name: str, known) -> str:
    """`` (did you mean 'x'?)`` with the known name nearest to ``name``, or ``""``.

    Nearest: equal once case and underscores are ignored (``mu_1`` -> ``mu1``), else the
    fewest single-character edits (Levenshtein distance, at most a third of the name),
    ties to the more similar (:class:`difflib.SequenceMatcher`)."""
    import difflib

    def squash(s: str) -> str:
        return s.replace("_", "").replace("-", "").lower()

    def distance(a: str, b: str) -> int:
        row = list(range(len(b) + 1))
        for i, ca in enumerate(a, 1):
            prev, row[0] = row[0], i
            for j, cb in enumerate(b, 1):
                prev, row[j] = row[j], min(row[j] + 1, row[j - 1] + 1, prev + (ca != cb))
        return row[-1]

    known = list(known)
    same = [k for k in known if squash(k) == squash(name)]
    if same:
        return f" (did you mean {same[0]!r}?)"
    scored = sorted(known, key=lambda k: (distance(name, k), -difflib.SequenceMatcher(None, name, k).ratio()))
    if scored and distance(name, scored[0]) <= max(1, len(name) // 3):
        return f" (did you mean {scored[0]!r}?)"
    return ""
