"""The torch side: a Dataset over the store and the BLOS-BEV model (needs the ``torch`` extra)."""
