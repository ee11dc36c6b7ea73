# Hydra's default job logging (terminal + <job name>.log in the run dir), except that the log file
# is created at the first message (logging.FileHandler delay), so a run that logs nothing leaves
# no empty train.log / evaluate.log / rl.log. Select another with hydra/job_logging=<name>.
version: 1
formatters:
  simple:
    format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
handlers:
  console:
    class: logging.StreamHandler
    formatter: simple
    stream: ext://sys.stdout
  file:
    class: logging.FileHandler
    formatter: simple
    filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log  # absolute file path
    delay: true  # opened at the first record
root:
  level: INFO
  handlers: [console, file]

disable_existing_loggers: false
