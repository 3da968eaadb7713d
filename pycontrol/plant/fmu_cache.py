"""The plant FMU built from a Modelica package (the shipped one by default), once per
cache folder, keyed by the package's content."""

from __future__ import annotations

from pathlib import Path


def default_fmu(cache=None, *, fmi_version: int = 3, platforms=None, log=None, modelica=None) -> Path:
    """The plant FMU built from a Modelica package, from the cache.

    The entry is keyed by [source_digest][pycontrol.plant.fmu.build.source_digest] (the
    package's content, the wrapper, the build code, the tool versions), so an edited
    package gives a new FMU and an unchanged one is built once per cache folder.

    Parameters
    ----------
    cache : Cache or None
        A [Cache][pycontrol.cache.Cache]; default the environment's
        ([default_root][pycontrol.cache.default_root]).
    fmi_version : int
        3 (default) or 2: the archive's FMI version.
    platforms : str or list of str or None
        The platforms it carries binaries for (part of the key;
        [resolve_platforms][pycontrol.plant.fmu.build.resolve_platforms]): default all this
        machine can build (x86_64-linux, and x86_64-windows and aarch64-linux with the
        cross compilers).
    log : callable or None
        Takes one line (e.g. ``print``): says when the FMU is built.
    modelica : ModelicaPackage or str or Path or None
        The package (or its folder); None: the shipped one.
    """
    import tempfile

    from pycontrol.cache import current, digest
    from pycontrol.plant.fmu.build import MODEL_IDENTIFIER, build_fmu, resolve_platforms, source_digest
    from pycontrol.plant.package import ModelicaPackage

    cache = cache if cache is not None else current()
    package = modelica if isinstance(modelica, ModelicaPackage) else ModelicaPackage.at(modelica)
    platforms = resolve_platforms(platforms)
    key = digest({"sources": source_digest(package, platforms=platforms), "fmi_version": fmi_version})
    with cache.lock("fmus", key):  # processes needing it at once build it once
        found = cache.get("fmus", key, suffix=".fmu", log=log)
        if found is not None:
            return found
        if log:
            log(f"building the FMI {fmi_version}.0 plant FMU ({', '.join(platforms)}) from the Modelica package "
                f"{package.label()} into {cache.root / 'fmus'}")
        with tempfile.TemporaryDirectory() as tmp:
            built = build_fmu(Path(tmp) / f"{MODEL_IDENTIFIER}.fmu", fmi_version=fmi_version, modelica=package,
                              platforms=platforms, objects=cache)
            return cache.put("fmus", key, built.read_bytes(), suffix=".fmu",
                             record={"model": package.class_name, "package_sha256": package.digest,
                                     "fmi_version": fmi_version, "platforms": list(platforms),
                                     "built_by": "pycontrol.plant.default_fmu"})


_temporary: dict[tuple, Path] = {}


def temporary_fmu(fmi_version: int = 3, *, log=None, modelica=None) -> Path:
    """The FMU of a Modelica package (None: the shipped one) built into a temporary folder,
    once per process and package content, removed at exit: the plant when there is no
    cache (``--no-cache``, ``cache=None``)."""
    from pycontrol.plant.package import ModelicaPackage

    package = modelica if isinstance(modelica, ModelicaPackage) else ModelicaPackage.at(modelica)
    key = (fmi_version, package.digest)
    if key not in _temporary:
        import atexit
        import shutil
        import tempfile

        from pycontrol.plant.fmu.build import build_fmu

        folder = tempfile.mkdtemp(prefix="pycontrol-fmu-")
        atexit.register(shutil.rmtree, folder, True)
        if log:
            log(f"no cache: building the plant FMU of {package.label()} in a temporary folder")
        _temporary[key] = Path(build_fmu(Path(folder) / "ServoArm.fmu", fmi_version=fmi_version, modelica=package))
    return _temporary[key]
