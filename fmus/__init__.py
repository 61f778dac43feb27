"""The five robocosim FMUs: pythonfmu slaves (:mod:`fmus.slaves`), their shared kit
(:mod:`fmus.slavekit`, also shipped inside each FMU) and the builder (:mod:`fmus.builder`).

Kept free of imports: this package is shipped in every FMU's resources.
"""
