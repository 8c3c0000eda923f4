site_name: combrl
site_description: Combinatorially hard long-horizon RL tasks in MuJoCo, with classical planners beside the learners
docs_dir: docs
strict: true
nav:
  - Home: index.md
  - Installing: install.md
  - Tasks: tasks.md
  - Library and command line: library.md
  - Planners and bounds: planners.md
  - The evaluation suite: evaluation.md
  - Learners: training.md
  - Learning studies: studies.md
  - Grids on Ray: grid.md
  - The same answer on every machine: reproducibility.md
  - Speed: speed.md
  - Layout and design decisions: design.md
