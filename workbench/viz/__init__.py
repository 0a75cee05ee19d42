"""Figures (plotly) and the interactive explorer (ipywidgets). Needs the notebook extra:
``pip install 'hev-workbench[notebooks]'``."""
