"""What the tests and the benchmarks share, and no service imports: real processes started and stopped as
a user would (:mod:`~teleview.harness.processes`), probes on the wire, services through a network
profile, and headless Chromium for the operator page (:mod:`~teleview.harness.browser`)."""
