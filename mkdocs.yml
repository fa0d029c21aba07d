site_name: phongfit
site_description: OpenGL's fixed-function lighting, exact and differentiable in JAX, and fitting of lights and materials to images
docs_dir: docs
site_dir: site

theme:
  name: readthedocs

nav:
  - Overview: index.md
  - Scene files: scene-format.md
  - Fitting: fitting.md
  - Explain, quiz, sensitivity: explain.md
  - The lighting lab: lab.md
  - The lighting equation: lighting.md
  - Errors and guarantees: errors.md
  - Performance: performance.md
  - Many fits and devices: scale-out.md
  - Python API: api.md
  - Code layout: layout.md

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
  - admonition

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
