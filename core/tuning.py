"""Tuning constants: block and buffer sizes and thresholds that trade memory or start-up cost
against speed. None changes a result; each was measured on a 2-core machine (see
``docs/performance.md``). Change them here, and measure with ``make bench``.
"""

#: ``run_ensemble``: the uniforms of one kernel call (one block of steps of a batch) stay below
#: this many bytes, so a block fits in memory beside the lattices and is drawn in one call.
UNIFORM_BLOCK_BYTES = 16 << 20

#: ``run_ensemble``: a batch holds about this many bytes of lattices (at least one sample per
#: thread); larger batches amortise the parallel kernel's start-up, smaller ones checkpoint
#: more often.
BATCH_BYTES = 256 << 20

#: ``ShearModel.run``: uniforms drawn per kernel call (a block of ``UNIFORMS_PER_RUN_BLOCK //
#: Lx`` steps, 2 MiB): one generator call per block instead of one per step.
UNIFORMS_PER_RUN_BLOCK = 1 << 18

#: Memory needs below this many bytes are not checked against ``/proc/meminfo`` (reading it
#: costs more than such an allocation; a failed allocation still says what it was).
MEMORY_CHECK_FROM = 64 << 20

#: Environments: each sub-env's generator is asked for this many doubles at a time (whole rows
#: of Lx): a generator call costs about 1 us plus 3 ns a double.
ENV_BUFFER_DOUBLES = 2048

#: Environments: from this many lattices on, observations are written by both cores (a
#: parallel region's start-up costs about 5 us).
ENV_PARALLEL_OBSERVE = 64

#: The look-ahead keeps the grid values of at most this many value sets (one per env config).
LOOKAHEAD_GRID_CACHE = 64
