site_name: opifex + fitting
site_description: Exact, differentiable JAX geometry for scientific ML, and fitting on top of it
docs_dir: docs
# `mkdocs build --strict` must pass: tests/test_docs_site.py builds the site into a temporary
# folder and checks that every page below exists and every page in docs/ is listed here
strict: true
theme:
  name: mkdocs

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Geometry:
          - Shapes, CSG and sampling: geometry/shapes-and-csg.md
          - Molecules and periodic cells: geometry/molecules.md
          - Riemannian manifolds: geometry/manifolds.md
          - Lie groups: geometry/groups.md
          - Topology: geometry/topology.md
          - Meshing: geometry/mesh.md
          - Coordinates: geometry/coordinates.md
      - Core problems:
          - PDE and quantum problems: core/problems.md
      - Neural operators:
          - Graph neural operator: neural/graph-operator.md
      - Fitting:
          - Fitting shapes: fitting/fit-shape.md
          - Starting guesses and RANSAC: fitting/initialisation.md
          - Relaxing molecules: fitting/relax.md
          - Training operators: fitting/train.md
          - Inverse design: fitting/design.md
  - Examples: examples.md
  - Choosing a solver: solvers.md
  - Conventions: conventions.md
  - Benchmarks: benchmarks.md
  - API reference:
      - Overview: api/index.md
      - opifex.geometry: api/geometry.md
      - opifex.geometry.shapes: api/geometry-shapes.md
      - opifex.geometry.csg: api/geometry-csg.md
      - opifex.geometry.sampling: api/geometry-sampling.md
      - opifex.geometry.molecular: api/geometry-molecular.md
      - opifex.geometry.manifolds: api/geometry-manifolds.md
      - opifex.geometry.algebra: api/geometry-algebra.md
      - opifex.geometry.topology: api/geometry-topology.md
      - opifex.geometry.mesh: api/geometry-mesh.md
      - opifex.geometry.coordinates: api/geometry-coordinates.md
      - opifex.core: api/core.md
      - opifex.neural: api/neural.md
      - fitting: api/fitting.md
      - fitting.constraints: api/fitting-constraints.md
      - fitting.losses: api/fitting-losses.md
      - fitting.energies: api/fitting-energies.md

markdown_extensions:
  - toc:
      permalink: true
  - admonition
  - tables
  - fenced_code
  - pymdownx.snippets:
      # the benchmark page includes the tables written by benchmarks/run.py
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            docstring_options:
              # several docstrings document two arguments on one line ("rtol, atol: ...")
              warn_unknown_params: false
              warn_missing_types: false
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            show_if_no_docstring: true
            show_bases: true
            members_order: source
            heading_level: 3
            filters: ["!^_"]
            merge_init_into_class: true
