"""Shared harnesses of the demo, the benchmarks and the tests: the lock-step SITL + session
rig, the fuzzer, and the loopback pilot."""
