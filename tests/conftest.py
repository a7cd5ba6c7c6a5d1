import os

import jax
import pytest

import railjax

# Before any JAX computation: float64, and two CPU devices so that the sharded paths run.
railjax.configure(host_devices=2)
# Notebooks executed by the suite run at reduced size.
os.environ.setdefault("RAILJAX_SMALL", "1")


@pytest.fixture(scope="session")
def params():
    """The reference car (preset dumitriu2016), shared by the test modules."""
    return railjax.load_preset("dumitriu2016")


@pytest.fixture(scope="session")
def patch(params):
    """Contact patch and Kalker coefficients of the reference car."""
    from railjax.model.creep import contact_patch

    return jax.jit(contact_patch)(params)
