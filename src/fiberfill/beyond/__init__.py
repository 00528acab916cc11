"""What fiberfill adds to the paper's method, each in its own module.

- ``contact``: fibers that touch but never cross (``--no-overlap``);
- ``density``: a density that varies in space (``--profile``, ``--density-volume``);
- ``mixture``: mixtures of fiber kinds (recipes);
- ``parts``: a recipe per closed part of a mesh (``--part-recipes``);
- ``stats``: the aggregate as a fibrous material (orientation, crimp, contacts, porosity);
- ``voxel``: solid voxel images of the fibers.

The paper's own steps are the package's top-level modules: ``crimp`` (fibers), ``shapes``
and ``sdf`` (the shape), ``place`` (placement), ``fit`` (adjustment), ``measure`` (fit
quality) and ``pipeline`` (the whole fill).
"""
