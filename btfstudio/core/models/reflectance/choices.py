"""The named choices of the reflectance fits, in a module without heavy imports, so that the command
line, the bench and the panel can offer them without loading numba."""

#: mapping estimators of :func:`~btfstudio.core.models.reflectance.plm.fit_mappings_field`
MAPPINGS = ("histogram", "regression", "best")

#: how refinement refits the lobes (see :mod:`btfstudio.core.models.reflectance.refine`)
DOMAINS = ("linear", "encoded", "encoded-l1", "both")
