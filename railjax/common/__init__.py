"""The foundation every layer may use: errors, units, precision, resource guard, safe files, JSON.

Nothing here imports another railjax package.
"""
