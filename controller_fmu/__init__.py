"""hyperstable: the neural-network adaptive decoupling controller as an FMI 2.0 FMU."""
__version__ = "0.1.0"
