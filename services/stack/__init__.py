"""Running and driving whole stacks: the router, `velkin up`, the demo, the scenario, `velkin call`,
and the one-process loop the benchmarks use.

The top of the layering: it may import any role; nothing but the CLI imports it.
"""
