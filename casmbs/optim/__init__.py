"""Optimization drivers independent of mechanics: the filter SQP of the nested method (:mod:`.filter_sqp`),
the condensed SQP of the simultaneous method (:mod:`.condensed_sqp`, on any
:class:`~casmbs.optim.condensed_sqp.ReducedSpaceProblem`) and the dense QP layer they share (:mod:`.qp`)."""
