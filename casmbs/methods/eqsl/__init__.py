"""The Equivalent Static Load method, adapted to the nonlinear finite-element formalism (paper sections 5.2, 7.3).

One package, a module per part (each imports only those listed before it):

* :mod:`~casmbs.methods.eqsl.per_body`: the paper's per-body ESLs in each body's corotational frame and
  the Eq. (24) chain (``eqsl_frame=body``);
* :mod:`~casmbs.methods.eqsl.system_level`: system-level ESLs, the whole mechanism with its drives frozen
  as one structure (``eqsl_frame=system``);
* :mod:`~casmbs.methods.eqsl.static_adjoint`: MMA on either static problem below, with adjoint gradients of
  the static responses (``static_driver=mma``; ``auto`` above 100 design variables);
* :mod:`~casmbs.methods.eqsl.static_problems` and :mod:`~casmbs.methods.eqsl.system_static`: the static
  multi-load-case problem (Eq. 20) of each;
* :mod:`~casmbs.methods.eqsl.feasible_end`: the tightened static limit after a fixed point that violates
  the dynamic limit;
* :mod:`~casmbs.methods.eqsl.certificate`: the nested polish from the EQSL design and its mass gap;
* :mod:`~casmbs.methods.eqsl.cycle`: the cycle itself, steps 1-6 and the Eq. (19) stop (``--method eqsl``);
* :mod:`~casmbs.methods.eqsl.handover`: ``--method eqsl+nested``;
* :mod:`~casmbs.methods.eqsl.floating_frame`: the original ESL of Kang, Park and Arora on floating-frame bodies
  (``--method eqsl-ffr``).

``casmbs.methods.eqsl.solve`` and ``parse_options`` are the cycle's; the former module names
(``casmbs.methods.esl``, ``esl_system``, ``eqsl_system``, ``eqsl_certificate``, ``eqsl_ffr``) remain as aliases.
"""
from .cycle import (DECLARED, DECLARED_POLISHED, DEFAULTS, HISTORY_KEYS, MAPPING_EXACT_TOL, MM, OPTIONS,  # noqa: F401
                    parse_options, select_frame, solve)
from .certificate import POLISH_PREFIX  # noqa: F401
from .static_problems import StaticProblem, StaticSolution  # noqa: F401
