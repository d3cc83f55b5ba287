"""The compiled step kernel of :mod:`wpsim.sim`.

- :mod:`wpsim.kernel.records`: what a scalar control law sees (``Err``, ``Ref``);
- :mod:`wpsim.kernel.stages`: the Fig. 4 stages as small compiled scalar functions, and the
  layout of a lane's state;
- :mod:`wpsim.kernel.template_lanes`: every stage of a step but the law, written once, in three
  phases over the lanes, for the ideal robot and the realistic one (a module per robot model);
- :mod:`wpsim.kernel.template_fused`: phase A with the law compiled in, and the loop over steps
  (one module per robot model for the six built-in laws, dispatched by law id; one per user
  law);
- :mod:`wpsim.kernel.build`: generation, compilation, the on-disk cache and its lock;
- :mod:`wpsim.kernel.engine`: lanes, the run queue, threads, trace and completions;
- :mod:`wpsim.kernel.fmath`: elementary functions on arrays with the same bits on every CPU.
"""

from __future__ import annotations
