"""The five pythonfmu slave scripts; each is copied to the root of its FMU's resources.

A script's module name (file stem) is the module pythonfmu imports inside the FMU, so the names
are prefixed with ``robocosim_`` to keep them apart from any module of a host process.
"""
