"""The plant FMU built from the shipped Modelica source, once per cache folder."""

from __future__ import annotations

from pathlib import Path


def default_fmu(cache=None, *, fmi_version: int = 3, platforms=None, log=None) -> Path:
    """The plant FMU built from the shipped Modelica source, from the cache.

    The entry is keyed by :func:`pycontrol.plant.fmu.build.source_digest` (the Modelica
    files, the wrapper, the build code, the tool versions), so an edited source gives a new
    FMU and an unchanged one is built once per cache folder.

    Parameters
    ----------
    cache : a :class:`pycontrol.cache.Cache`; default the environment's
        (:func:`pycontrol.cache.default_root`).
    fmi_version : 3 (default) or 2: the archive's FMI version.
    platforms : the platforms it carries binaries for (part of the key;
        :func:`pycontrol.plant.fmu.build.resolve_platforms`): default all this machine can
        build (x86_64-linux, and x86_64-windows and aarch64-linux with the cross compilers).
    log : callable taking one line (e.g. ``print``): says when the FMU is built.
    """
    import tempfile

    from pycontrol.cache import current, digest
    from pycontrol.plant.fmu.build import MODEL_IDENTIFIER, build_fmu, resolve_platforms, source_digest

    cache = cache if cache is not None else current()
    platforms = resolve_platforms(platforms)
    key = digest({"sources": source_digest(platforms=platforms), "fmi_version": fmi_version})
    with cache.lock("fmus", key):  # processes needing it at once build it once
        found = cache.get("fmus", key, suffix=".fmu", log=log)
        if found is not None:
            return found
        if log:
            log(f"building the FMI {fmi_version}.0 plant FMU ({', '.join(platforms)}) from the Modelica source "
                f"into {cache.root / 'fmus'}")
        with tempfile.TemporaryDirectory() as tmp:
            built = build_fmu(Path(tmp) / f"{MODEL_IDENTIFIER}.fmu", fmi_version=fmi_version, platforms=platforms,
                              objects=cache)
            return cache.put("fmus", key, built.read_bytes(), suffix=".fmu",
                             record={"model": "ContourArm.ServoArm", "fmi_version": fmi_version,
                                     "platforms": list(platforms), "built_by": "pycontrol.plant.default_fmu"})


_temporary: dict[int, Path] = {}


def temporary_fmu(fmi_version: int = 3, *, log=None) -> Path:
    """The FMU of the shipped Modelica source built into a temporary folder, once per
    process, removed at exit: the plant when there is no cache (``--no-cache``,
    ``cache=None``)."""
    if fmi_version not in _temporary:
        import atexit
        import shutil
        import tempfile

        from pycontrol.plant.fmu.build import build_fmu

        folder = tempfile.mkdtemp(prefix="pycontrol-fmu-")
        atexit.register(shutil.rmtree, folder, True)
        if log:
            log("no cache: building the plant FMU of the shipped Modelica source in a temporary folder")
        _temporary[fmi_version] = Path(build_fmu(Path(folder) / "ServoArm.fmu", fmi_version=fmi_version))
    return _temporary[fmi_version]
