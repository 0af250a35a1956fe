"""Pictures both front ends draw (the viewer's page and the Rerun recordings): the palette, boxes
with their tags, legends and heatmaps. Pure functions of RGB uint8 arrays; imports core_model at
most (scripts/import_graph.py)."""
