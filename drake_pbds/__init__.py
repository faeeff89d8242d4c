"""drake_pbds: hybrid QP-PBDS control of torque-controlled robot arms in Drake."""

__version__ = "0.1.0"
