"""Integrators beside ReSTIR DI (clrestir.pipeline): ReSTIR PT in ``pt``."""
