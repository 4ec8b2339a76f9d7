"""The sidebar tab "PSE" in the 3D viewport: panels in the order of the workflow.

Panels only draw: they read properties and stored results and call operators. May import
:mod:`pse_addon.properties`, :mod:`pse_addon.scene` (to read what a study stored) and :mod:`pse_addon.edit`.
"""
