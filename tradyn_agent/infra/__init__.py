"""Infrastructure shared by every layer: atomic files and marked doc sections, interrupts,
provenance, torch threads and bf16, tables and plots, argument types. Nothing here knows the model."""
