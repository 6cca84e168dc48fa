# Shared by the training recipes (source it): each `satpose` command run is appended
# to $log (quoted, without the work folder's path) and, with DRY set, printed instead
# of run; finished stages leave OUT/.done and are skipped when the recipe is rerun.
# OUT/.done holds the command that made OUT, and a skipped stage is recorded by it:
# a folder made by hand (another command, then OUT/.done written with that command)
# is listed as it was made, not as the recipe would have made it; an empty .done
# stands for the recipe's own command.
# The recipe sets: work, log, extra, stages, dry, and sp (the satpose command, an array).
n_stage=0

line_of() {  # the satpose command line of ARGS, quoted, without the work folder's path
  local line
  line=$(printf 'satpose'; printf ' %q' "$@")
  echo "${line//$work\//}"
}

record() {  # append a satpose command to $log (a finished stage's too: the card lists all)
  line_of "$@" >> "$log"
  [ -z "$dry" ] || line_of "$@"
}

run() {  # run a satpose command, and record it
  record "$@"
  [ -n "$dry" ] || "${sp[@]}" "$@"
}

finished() {  # finished OUT ARGS...: record a skipped stage by OUT/.done (else by ARGS)
  local out=$1
  shift
  [ -z "$dry" ] || return 0
  if [ -s "$out/.done" ]; then
    cat "$out/.done" >> "$log"
  else
    record "$@"
  fi
}

stage() {  # stage RUN ARGS...: a `satpose train` stage, skipped once finished
  local out=$1
  shift
  n_stage=$((n_stage + 1))
  if [ "$n_stage" -gt "$stages" ]; then
    echo "stopping before stage $n_stage (STAGES=$stages)"
    exit 0
  fi
  # shellcheck disable=SC2086
  if [ -f "$out/.done" ]; then
    finished "$out" train "$@" --out "$out" --no-progress $extra
    echo "stage $n_stage: $out finished"
    return
  fi
  # shellcheck disable=SC2086
  run train "$@" --out "$out" --no-progress $extra
  # shellcheck disable=SC2086
  [ -n "$dry" ] || line_of train "$@" --out "$out" --no-progress $extra > "$out/.done"
}

rendered() {  # rendered DIR ARGS...: satpose render, once
  local out=$1
  shift
  if [ -f "$out/.done" ]; then
    finished "$out" render "$out" "$@"
  else
    run render "$out" "$@" && { [ -n "$dry" ] || line_of render "$out" "$@" > "$out/.done"; }
  fi
}
