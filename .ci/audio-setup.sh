#!/usr/bin/env bash
# A virtual microphone for tests/test_app_inputs.py on a machine without a sound card: a
# PulseAudio daemon with a null sink "corob_null", whose monitor PortAudio sees as an input
# through ALSA's pulse plugin (the kernel's snd-aloop is not loadable in containers).
#
# Run it (`bash .ci/audio-setup.sh`), as root on Debian/Ubuntu to install what is missing.
# Idempotent and quiet; it never fails: when audio cannot be set up it prints one line
# saying why, and the microphone test skips with that reason.  Daemon log:
# ${TMPDIR:-/tmp}/corob-audio-setup.log.

corob_audio_setup() {
    local log="${TMPDIR:-/tmp}/corob-audio-setup.log"
    local sink=corob_null
    local pkgs="libportaudio2 pulseaudio pulseaudio-utils libasound2-plugins"
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
        local missing="" p
        # dpkg -s succeeds for removed packages whose config files remain: ask for the status.
        for p in $pkgs; do
            case "$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null)" in
                *" installed") ;;
                *) missing="$missing $p" ;;
            esac
        done
        if [ -n "$missing" ]; then
            if ! { apt-get update -qq && DEBIAN_FRONTEND=noninteractive \
                    apt-get install -y -qq --no-install-recommends $missing; } >>"$log" 2>&1; then
                echo "audio-setup: could not install$missing (see $log); the microphone test will skip"
                return 0
            fi
        fi
    fi
    if ! command -v pulseaudio >/dev/null 2>&1 || ! command -v pactl >/dev/null 2>&1; then
        echo "audio-setup: PulseAudio is not installed (apt install$(printf ' %s' $pkgs)); the microphone test will skip"
        return 0
    fi
    local started=0 i
    if ! pactl info >/dev/null 2>&1; then
        # Root gets a per-user daemon (with a warning in the log) rather than --system mode,
        # whose clients need group membership; it must never exit when idle between tests.
        pulseaudio --daemonize=yes --exit-idle-time=-1 --high-priority=yes --realtime=yes \
            --log-target="file:$log" >>"$log" 2>&1 || true
        for i in $(seq 50); do pactl info >/dev/null 2>&1 && break; sleep 0.1; done
        if ! pactl info >/dev/null 2>&1; then
            echo "audio-setup: the PulseAudio daemon did not start (see $log); the microphone test will skip"
            return 0
        fi
        started=1
    fi
    if ! pactl list short sinks 2>/dev/null | grep -q "^[0-9]*[[:space:]]$sink[[:space:]]"; then
        if ! pactl load-module module-null-sink sink_name=$sink rate=48000 \
                sink_properties=device.description=$sink >>"$log" 2>&1; then
            echo "audio-setup: PulseAudio refused a null sink (see $log); the microphone test will skip"
            return 0
        fi
    fi
    # A suspended null sink's monitor delivers no samples at all until something plays.
    pactl unload-module module-suspend-on-idle >/dev/null 2>&1 || true
    if [ "$started" = 1 ]; then
        # Only a daemon started here is ours to re-point; the test names the sink itself.
        pactl set-default-sink $sink >/dev/null 2>&1 || true
        pactl set-default-source $sink.monitor >/dev/null 2>&1 || true
    fi
    echo "audio-setup: PulseAudio null sink $sink ready (input: $sink.monitor)"
    return 0
}

corob_audio_setup
