"""Ray actors that hold a compiled simulator and evaluate batches of controls."""
