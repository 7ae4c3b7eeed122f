"""Analysis tools of :mod:`admittance`."""
