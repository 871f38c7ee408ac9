"""PNG figures (matplotlib, Agg backend: no display needed)."""
import matplotlib

matplotlib.use("Agg")
