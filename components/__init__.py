"""Pure numpy/scipy core of ftcfmu: plant model, UIO design, fault estimation, PIM.

No FMI imports here: the FMU slave classes in ``fmus/`` are thin adapters over
these modules.  Modules use relative imports only, so that the package can be
vendored inside each FMU under a unique name.
"""
