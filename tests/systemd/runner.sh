#!/bin/bash
# Inside the container (tests/systemd/run_container.py boots it): start the simulated vehicle
# and the shipped crawlerd.service, watch it become active, stall its loop (SIGUSR1, the test
# hook) until the watchdog restarts it, stop it, and leave everything in /out.
set -u
OUT=/out
now() { date +%s.%N; }
mark() { echo "$1 $(now)" >> "$OUT/marks"; }
show() { systemctl show crawlerd -p ActiveState -p SubState -p MainPID -p NRestarts \
           -p StatusText -p Result | paste -sd '\t'; }  # KEY=value, tab-separated

# wait_for CONDITION TIMEOUT_S: poll a shell condition every 50 ms, logging the unit's state
wait_for() {
    local deadline=$(( $(date +%s) + $2 ))
    while [ "$(date +%s)" -le "$deadline" ]; do
        echo "$(now) $(show)" >> "$OUT/timeline"
        if eval "$1"; then return 0; fi
        sleep 0.05
    done
    return 1
}

mark runner_started
ip route add 224.0.0.0/4 dev lo        # udp_multicast's group, delivered on loopback
ip -o link show > "$OUT/links"
getent passwd crawlerd > "$OUT/user" || echo "no crawlerd user" > "$OUT/user"

systemctl start crawlerd-sim
# numba compiles the plant on its first start (cached in /out/numba-cache for the next runs)
wait_for 'journalctl -u crawlerd-sim -q --no-pager | grep -q "crawlerd.sim: running"' 60
mark sim_started
systemctl start --no-block crawlerd
mark crawlerd_start
if wait_for '[ "$(systemctl is-active crawlerd)" = active ]' 30; then mark crawlerd_active; fi
systemctl show crawlerd -p ExecMainStartTimestampMonotonic -p ActiveEnterTimestampMonotonic \
    -p NRestarts > "$OUT/first_start"
cat "/proc/$(systemctl show crawlerd -p MainPID --value)/limits" > "$OUT/limits" 2>&1  # LimitRTPRIO applied?
sleep 2                                 # tracking; WATCHDOG=1 every second

restarts=$(systemctl show crawlerd -p NRestarts --value)
mark stall
systemctl kill --kill-whom=main -s SIGUSR1 crawlerd
if wait_for "[ \$(systemctl show crawlerd -p NRestarts --value) -gt $restarts ]" 20; then
    mark restarted
fi
if wait_for '[ "$(systemctl is-active crawlerd)" = active ]' 30; then mark active_again; fi
sleep 1

mark stop
systemctl stop crawlerd
mark stopped
systemctl show crawlerd -p Result -p ExecMainStatus -p ExecMainCode -p ActiveState \
    -p NRestarts > "$OUT/after_stop"
systemctl status --no-pager -l crawlerd > "$OUT/status" 2>&1
systemctl stop crawlerd-sim
journalctl -u crawlerd --no-pager -o short-monotonic > "$OUT/journal" 2>&1
ls -l /var/log/crawlerd > "$OUT/telemetry_files" 2>&1
cp /var/log/crawlerd/telemetry*.csv "$OUT/" 2>/dev/null
journalctl -u crawlerd-sim --no-pager > "$OUT/journal-sim" 2>&1
journalctl -b --no-pager -p warning > "$OUT/journal-warnings" 2>&1
mark done
