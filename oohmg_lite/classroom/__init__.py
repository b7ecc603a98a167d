"""What shows the method to people: figures (``viz``), live 3D widgets (``widgets``), the user study of the
paper's Sec. 2.7 (``study``) and the playground of notebook 07 (``playground``).

The method's modules (``oohmg_lite.tpa``, ``oohmg_lite.text2pose``, ...) never import from here.
"""
