"""The paper's studies built on core: sweeps, the outer-loop baseline, distillation, resume capsules, reports and
statistics, training cards, renders and the overestimation study."""
