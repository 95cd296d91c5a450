"""FilterConfig: every tunable of the batched filter, with its default and unit, validated once."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from magslam_warp.errors import MagslamError
from magslam_warp.recording import FLOAT32_MAX

LASER_MODEL_NAMES = ("count", "beam")
RESAMPLER_NAMES = ("systematic", "stratified", "multinomial")
MAP_DESIGN_NAMES = ("shared", "particle")
PROPOSAL_NAMES = ("none", "scanmatch")
MOTION_MODEL_NAMES = ("velocity", "odometry")
ODOMETRY_SIGN_NAMES = ("logged", "auto")


@dataclass(frozen=True)
class FilterConfig:
    """Configuration of the particle-filter SLAM engine (SI units; magnetometer in sensor units).

    Attributes:
        particle_count: Particles per run while mapping (default 200).
        hijack_particle_count: Particles per run after a hijack, spread over the mapped area
            (default 3000); all particle arrays are allocated at this size.
        reloc_iterations: K, entries processed without map updates after a hijack (default 150:
            12 s, about 3.6 m of driving at 0.3 m/s and 0.08 s a step). The paper lets the filter
            run "for a number of iterations" on the following data; the magnetic term needs the
            robot to cross a few anomalies (they change by 20-30 % over 3 m) before it can tell
            the 5 m furniture period apart, and 40 entries (1 m) were not enough.
        reloc_convergence_spread: End relocalisation early once the weighted RMS spread falls
            below this [m] after at least ``reloc_min_iterations`` entries and
            ``reloc_min_travel`` metres (or ``reloc_min_turn`` radians); 0 disables the test
            (default 0.25). A cloud that has collapsed to one place (converged spreads are
            0.02-0.05 m, multi-modal ones metres) has nothing left to choose between, so the
            rest of K would only cost time (a 3000-particle entry costs ~9x a mapping one).
        reloc_min_iterations: Entries before the convergence test may end relocalisation
            (default 60). A cloud can collapse onto a look-alike place while a handful of
            particles hold on at the true one and win it back over the next steps through the
            magnetic term (seen up to iteration 42 on hallway-elevator); ending at the first
            collapse lost 1 of 10 seeds there. A count of scans stands for a distance only at one
            scan rate: 60 entries are 1.4 m of the simulated corridor (0.024 m a step) but about
            60 m of a CARMEN log (a scan every ~1 m), where the frozen map is left behind and
            the relocalising cloud, scored without climbing, loses a pose it held
            (``reloc_min_travel``). :data:`PARTICLE_DESIGN` sets 0 and the minimum in metres.
        reloc_min_travel: Odometry distance [m] driven since the reappearance before the
            convergence test may end relocalisation (default 0: no minimum but the entries').
            Evidence that tells look-alike places apart comes from moving past what differs
            between them, not from scoring the same view again: the simulated corridor's
            magnetic look-alikes were won back within 1.0 m (iteration 42 at 0.024 m a step),
            and the 60-entry minimum that settled them is 1.44 m there. :data:`PARTICLE_DESIGN`
            takes that distance, 1.5 m, in place of the entries (BENCHMARKS.md, *A minimum in
            metres*): csail's injected hijacks had their clouds on the true pose from 3-20 scans
            in and lost it after 50-55 (the robot turns 35-56 degrees a scan at steps 357-362,
            which the unclimbed, tempered relocalising cloud does not follow), before 60 scans
            let the test end it; with 1.5 m the three CARMEN logs relocalise 16/18 against 12/18
            (csail 6/6 against 2/6) on the same points, and the simulated hijacks keep their
            verdicts. Every minimum from 1.5 to 30 m ends those logs' clouds on the same poses:
            the value rests on the simulated corridor, where it was measured.
        reloc_min_turn: Or the odometry turn [rad] since the reappearance, for a robot that turns
            in place (default 0: turning does not count). Either minimum lets the test end it.
        reloc_noise_scale: Factor on the motion-noise ranges while relocalising (default 12:
            +-0.7 m/s and +-0.6 rad/s at 0.3 m/s, i.e. +-6 cm and +-3 deg a step). This is the
            roughening that lets a cluster of particles move: resampling at every entry squeezes
            a cluster to a point within ~8 entries, and at the mapping noise (+-7 mm a step) a
            cluster that settled 0.3-0.5 m off along the corridor (the laser pins the along-track
            position poorly) can never reach the true pose, where the magnetic term would
            reward it. Measured on hallway-elevator.mcap (10 independent seeds, laser+mag):
            1.5 -> 5/10 closed, 4 -> 3/6, 8 -> 9/10, 12 -> 10/10, 16 -> 10/10; laser alone at
            12: 4/10 (its failures 5 and 10 m off: the furniture period). This is a factor on the
            paper's per-step velocity noise; GMapping's odometry model (``motion_model``
            ``"odometry"``) already grows with the distance driven, and on real logs that process a
            scan every ~1 m (CARMEN's) 12 times it is 1.2 m and 2.4 rad (137 deg) of noise a scan, which
            scatters any cloud: :data:`PARTICLE_DESIGN` takes 1 (BENCHMARKS.md, *Injected hijacks
            on real logs*: 0/18 -> 13/18 relocalised with the uniform reset, 14/18 with the
            global search).
        reloc_temperature_scale: Factor on the laser temperature while relocalising (default 4:
            6 beams per nat for the count model). Right after a hijack the particles sit far
            apart and, at the mapping temperature (~30 nats between a good and a poor match of
            ~45 beams), the first scan collapsed the whole cloud onto one look-alike place
            before the magnetic term (a few nats per step) had any say.
        reloc_laser_tolerance: Count-model match tolerance while relocalising [m] (default 0.4).
            With 3000 particles over ~140 m^2 of corridor hardly one lies within the 0.15 m
            mapping tolerance (and 1 deg of yaw moves an 8 m beam by 0.14 m), so the count is
            a needle field; the wider tolerance gives the true place a basin the resampling and
            motion noise can climb into. Mapping (tracking) keeps ``laser_tolerance``.
        reloc_mag_temperature_scale: Divisor of the magnetic log-likelihood (and of
            ``mag_unknown_score``) while relocalising (default 1.0: untempered). The paper's weight
            is the product p(L | x) p(B | x); with the laser tempered by ``reloc_temperature_scale``
            and the magnetic term not, the product is taken at two temperatures. Tempering both
            alike (4) changed nothing on the two-lap loop's look-alike places: 9/21 relocalized
            forks before and after (benchmarks/NOTES.md, look-alike places), and it costs the
            paper's case: hallway-elevator's marked hijack, 10 seeds, laser+mag 9/10 -> 7/10.
        reloc_scan_match: With the scan-matched proposal, hill-climb the relocalising cloud too
            (default True: every particle of the uniform reset, 3000, climbs at every scan). False
            weights it by the matched likelihood at its sampled pose without climbing (the
            likelihood field, as AMCL's global localisation does) until the relocalisation ends
            and the cloud is back to ``particle_count``, which then climbs as before: each
            relocalising scan costs one evaluation per particle instead of a climb of tens of them.
        reloc_global_search: At a hijack's reappearance, search the relocalisation map globally
            for the first scan and seed the relocalising cloud from the best candidates
            (:mod:`magslam_warp.kernels.globalsearch`: Mixture MCL's draw from the sensor model,
            with Cartographer's bound over candidate boxes) instead of leaving all
            ``hijack_particle_count`` particles uniform (default False: the paper's reset). The
            candidates are scored with the filter's own relocalising weight (the likelihood field
            with the scan-matched proposal, else the count model; plus the magnetic term in
            ``laser+mag`` mode), climbed by the scan matcher where the proposal is on, and
            ``reloc_search_uniform`` of the cloud stays uniform. Not on saved maps, nor in ``mag``
            mode (one scalar reading does not rank a building).
        reloc_search_step: Position spacing of the search and edge of its boxes [m] (default 0.3;
            rounded to whole cells). Positions are the box centres whose cell is free by
            ``hijack_free_threshold``; a box bounds every pose within it.
        reloc_search_yaw_step: Yaw box width [rad] (default 0.05, 2.9 deg: an 8 m beam's end point
            moves at most 0.2 m within a box); yaws over the full circle, or over the compass band
            (``compass_error``) where the uniform reset draws within it.
        reloc_search_candidates: K, the most candidates seeded (default 128): distinct poses (no two
            within one box of each other), best first by exact score, from a frontier of 4 K boxes
            of largest bound. Each gets ``(1 - reloc_search_uniform) hijack_particle_count / K``
            particles (21 at the defaults), uniform within a sixth of a box around it: the
            frontier's sub-box spacing, so one of them lies near the climb's basin.
        reloc_search_uniform: Fraction of the relocalising cloud left uniform over the free cells
            (default 0.1), so a scan that ranks the true place outside the K candidates (a map
            that changed, a scan seeing mostly unmapped space) can still be recovered from, as
            AMCL's random injection does.
        reloc_resample_ess_ratio: ``resample_ess_ratio`` on relocalisation entries (default 1.0:
            every entry, the paper). Below 1 the weights of the entries between resamplings add up
            (the carry), so evidence that separates two places only over several scans is weighed
            before a resampling can drop either place. The last relocalisation entry always
            resamples (to ``particle_count``). 0.5 changed nothing on the two-lap loop (world seed
            11: 5/9 forks relocalized before and after, the same ones; benchmarks/NOTES.md), nor
            on hallway-elevator's marked hijack (laser+mag 9/10, laser 2/10 -> 1/10).
        hijack_free_threshold: At a hijack, particles are drawn uniformly over the known cells
            whose log-odds are below this (default -3.0: observed free at least ~8 times more
            than occupied). The paper spreads them over "the entire map"; cells outside the
            corridor that a rare no-return reading cleared once (log-odds -0.4) would otherwise
            take 60 % of the particles (measured on hallway-elevator: 37 % landed in the
            corridor with threshold 0, 82 % with -3, the rest in the lobby). Measured before
            no-return beams stopped at mapped walls (kernels/mapping.py); since then 0 and -3 give
            mixed results over 10 seeds (office-loop laser+mag 24/30 vs 23/30, hallway-elevator
            8/10 vs 9/10), so -3 stays: it also keeps particles off cells seen free only once.
        speed_error: Half-width of the uniform speed noise [m/s] (default 0.03).
        speed_error_ratio: Extra half-width per unit |speed| [1] (default 0.1).
        turn_rate_error: Half-width of the uniform turn-rate noise [rad/s] (default 0.05).
        turn_rate_error_ratio: Extra half-width per unit |turn rate| [1] (default 0.1).
        compass_error: Yaw is clamped to within this of the compass heading [rad] where a compass
            reading exists, and after a hijack the yaw is drawn within this of the compass
            instead of over [-pi, pi); 0 disables the compass (default 0.7, 40 deg). The compass
            (a clockwise heading: the recording's, else atan2(By, Bx) of the magnetometer, see
            ``engine.compass_headings``) is put into the SLAM frame by the heading at the run's
            first schedule entry. The paper feeds the compass to the motion model in both modes;
            it rules out the 180-degree mirror of a corridor, which the laser cannot and the
            magnetic term could not in time (with the compass off every seed of hallway-elevator
            relocalised into the mirror or a look-alike place). The simulated compass is distorted by the
            anomalies: on hallway-elevator it deviates from the true relative heading by 8 deg
            (median), 20 (p90), 32 (p99), 39 (max), so 40 deg rarely binds while mapping.
        laser_model: ``"count"`` (the paper's matching-beam count) or ``"beam"`` (Thrun's beam
            mixture) (default ``"count"``).
        laser_tolerance: A beam matches when |expected - measured| < this [m] (default 0.15).
        laser_temperature: Count model log-weight = matches / temperature [beams] (default 1.5).
        beam_temperature: Beam model log-weight = sum log p / temperature (default 4.0).
        beam_sigma: Beam model hit standard deviation [m] (default 0.1).
        beam_lambda_short: Beam model short-reading rate [1/m] (default 0.5).
        beam_z_hit: Beam model hit weight (default 0.8).
        beam_z_short: Beam model short weight (default 0.05).
        beam_z_max: Beam model max-range weight (default 0.05).
        beam_z_rand: Beam model uniform weight (default 0.1).
        beam_stride: Score every n-th beam (default 4).
        max_range: Ray-cast maximum range R [m], capped by the sensor's range_max (default 8.0).
        cell_size: Occupancy cell size [m] (default 0.1).
        log_odds_occupied: Log-odds added to a hit cell (default 0.85).
        log_odds_free: Log-odds added to a traversed cell (default -0.4).
        log_odds_min: Lower clamp of the log-odds (default -4.0).
        log_odds_max: Upper clamp of the log-odds (default 4.0).
        occupied_threshold: A cell is occupied for the ray cast when its log-odds exceed this
            (default 0.0, i.e. p > 0.5); unknown cells (log-odds 0) count as free.
        free_clear_limit: A no-return reading clears cells up to this range [m] (default 4.0),
            and its clearing stops before the first cell already mapped occupied (log-odds above
            ``occupied_threshold``): a no-return means nothing was seen, not that a mapped wall
            is gone. Without the stop, random no-return dropouts cleared fans of cells through
            the walls, which the final maps showed and the hijack reset drew particles into.
            Returns keep the paper's update (every crossed cell freed).
        map_beam_stride: Map every n-th beam (default 1).
        mag_cell_size: Magnetic map cell size [m] (default 0.2).
        mag_sigma: Magnetic likelihood standard deviation [sensor units] (default 1.0: the
            readings of hallway-elevator's segment 1 differ from the map built from them by
            0.75 uT RMS: 0.3 uT sensor noise plus the field's change over the map's 0.2 m cells
            and the pose error).
        mag_unknown_score: Magnetic log-weight where the map is unknown (default -0.5, the mean
            score of a correct match, so unknown places are neither favoured nor penalised; see
            :mod:`magslam_warp.kernels.magnetic` for what 0 and the marginal likelihood did).
        mag_fill_radius: Unknown magnetic cells are filled from known cells within this [m]
            (default 0.6).
        resampler: ``"systematic"``, ``"stratified"`` or ``"multinomial"`` (default systematic).
        resample_ess_ratio: Resample when ESS < ratio * n; >= 1 resamples at every entry, as the
            paper does (default 1.0). Selective resampling (GMapping's ``resampleThreshold``
            0.5, :data:`GMAPPING`) keeps the particles and accumulates their log-weights while
            the weights are still even: every resampling throws hypotheses (and, with
            per-particle maps, their maps) away, so resampling only when ESS has collapsed keeps
            the diversity a loop closure needs (Grisetti et al. 2007, III-B).
        map_design: ``"shared"``: one occupancy and one magnetic map per run, written from the
            weighted mean pose (the paper); ``"particle"``: a Rao-Blackwellized filter, every
            particle carries its own occupancy and magnetic map, written from its own pose, and
            resampling copies a map only where it duplicates a particle (an unselected
            particle's map is overwritten). A map built from the mean of a cloud that has not
            converged gets doubled walls that every later match is made against; a particle's
            own map is consistent with its own trajectory, so a loop is closed (or not) by
            whole hypotheses. Maps per run: 1 or ``particle_count``; while relocalising after a
            hijack every particle uses the map of the best particle at the hijack (default
            ``"shared"``).
        proposal: ``"none"``: particles are drawn from the motion model and weighted by the
            laser model; ``"scanmatch"``: GMapping's improved proposal, each particle's
            motion-model pose is refined against its own map by the hill-climbing scan
            matcher (:mod:`magslam_warp.kernels.scanmatch`) and weighted by the matched
            likelihood, which concentrates the particles where the scan fits instead of
            spending them on poses the laser rules out (Grisetti et al. 2007, III-A). It
            applies where the laser is scored (``laser``, ``laser+mag``); in ``mag`` mode the
            proposal is the motion model (default ``"none"``).
        motion_model: ``"velocity"``: the paper's uniform speed and turn-rate errors
            (``speed_error`` ...); ``"odometry"``: GMapping's odometry model, the logged
            odometry increment (dx, dy, dyaw) in the robot frame perturbed by Gaussians with
            standard deviations ``srr |dx| + str |dyaw| + 0.3 srr |dy|`` (x),
            ``srr |dy| + str |dyaw| + 0.3 srr |dx|`` (y) and ``stt |dyaw| + srt |d|`` (yaw),
            drawn at every scan as GMapping's ``drawFromMotion`` does, so the noise grows with
            the distance driven and not with the number of scans a log happens to hold
            (default ``"velocity"``).
        odom_srr: Odometry model: translation error per metre of translation [m/m] (default 0.1,
            GMapping's ``srr``).
        odom_srt: Odometry model: rotation error per metre of translation [rad/m] (default 0.2,
            ``srt``).
        odom_str: Odometry model: translation error per radian of rotation [m/rad] (default 0.1,
            ``str``).
        odom_stt: Odometry model: rotation error per radian of rotation [rad/rad] (default 0.2,
            ``stt``).
        odom_noise_prior: With the odometry model, the scan-matched proposal and its motion bound,
            and > 0: each run learns a factor on ``odom_srt`` and ``odom_stt`` for the heading
            noise its particles are drawn with, from its own matches: the mean of the squared
            heading errors of its highest-weight particle against the odometry's prediction, in
            units of the model's sigma, with this many pseudo-observations of factor 1 (GMapping's
            coefficients) as the prior (10: ten processed scans' worth, five metres). Eliazar & Parr
            (2004) learn a motion model from the filter's corrections the same way. Default 0:
            GMapping's fixed model; the particle design (:data:`PARTICLE_DESIGN`) sets 10.
            GMapping's 0.2 rad/m is one robot's: the reference's true
            heading errors are 0.03-0.99 of it (rms) on the four CARMEN logs, and where it is five
            times too wide the cloud spreads over +-30 deg between scans and the climb of a scan
            that barely overlaps the map can settle on a look-alike turned 25 deg (fhw seed 6:
            5.35 m; learned, 0.136 m). In session 7 freiburg-079 then lost its return loop in
            5 of 10 seeds instead of 1: that was its odometry's lost reversing, not the heading
            noise (``odometry_sign``); with the signs from the scans, ten seeds of each CARMEN
            log give medians 0.148 / 0.164 / 0.102 / 0.105 m (csail / fhw / seattle /
            freiburg-079) and largest 0.181 / 0.232 / 0.119 / 0.113 m, against 0.157 / 0.194 /
            0.102 / 0.107 and 0.225 / 5.352 / 0.116 / 0.116 with the fixed model (BENCHMARKS.md,
            *The learned heading noise with the scans' signs*). The motion
            bound keeps GMapping's coefficients either way (its support must hold the errors'
            heavy tails: bounded at the learned factor, csail's median went 0.157 -> 0.178 m).
            Relocalising runs draw with the fixed model.
        linear_update: Process a scan (weight, resample, map) only once the odometry has moved
            this far [m] since the last processed scan; 0 processes every scan (default 0, the
            paper). GMapping's ``linearUpdate`` (ROS slam_gmapping's default 1.0 m;
            :data:`PARTICLE_DESIGN` processes a scan every 0.5 m, twice as often, at twice the
            matching cost, so that a long corridor, which pins the along-track position poorly,
            is matched more often; 1.0 m was not measured):
            consecutive scans of a slow robot see the same thing, so weighting each of them
            multiplies one observation's likelihood many times (over-confident weights that
            collapse the cloud) and spends time for nothing; between processed scans the
            particles follow the motion model. A run that relocalises after a hijack processes
            every scan (the paper's recipe counts iterations in scans).
        angular_update: ... or once it has turned this far [rad] (default 0: every scan;
            GMapping's ``angularUpdate`` 0.5 rad).
        usable_range: Beams longer than this [m] only clear free space up to it and never mark
            a wall (GMapping's ``maxUrange``), and the scan matcher ignores them; 0: no limit
            beyond the sensor's ``range_max`` (default 0). Far returns hit walls at grazing
            angles and move by metres with a degree of heading error, so a map written from them
            is smeared; near ones carry the geometry.
        match_kernel_size: Scan matcher search window half-size [cells] (default 1, GMapping's
            ``kernelSize``); the matcher's parameters are GMapping's ROS defaults, see
            :mod:`magslam_warp.kernels.scanmatch`.
        match_score_sigma: Matcher score term exp(-d^2 / this) [m^2] (default 0.05, ``sigma``).
        match_likelihood_sigma: Matched log-likelihood -d^2 / this per beam [m^2] (default 0.075,
            ``lsigma``).
        match_beam_skip: Matcher uses every (n + 1)-th beam (default 0, ``lskip``).
        match_linear_step: Hill-climbing initial x, y step [m] (default 0.05, ``lstep``).
        match_angular_step: Hill-climbing initial yaw step [rad] (default 0.05, ``astep``).
        match_iterations: Step halvings before the climb stops (default 5, ``iterations``).
        match_minimum_score: A refined pose is kept only when its score exceeds this (default 0,
            ``minimumScore``); otherwise the particle keeps its motion-model pose.
        match_gain: The matched log-likelihood enters the log-weight divided by
            ``match_gain * particle_count`` (default 3, GMapping's ``obsSigmaGain``, which
            ``normalize`` divides by the particle count too): the raw likelihood of hundreds of
            beams (-d^2 / 0.075 each) would collapse any cloud onto one particle at every scan.
        match_motion_bound: The hill climb stays within this Mahalanobis distance (on the axes
            ``match_motion_bound_axes`` names) of each particle's motion-model prediction (its pose
            at its last processed scan composed with the odometry since; the covariance is the
            motion model's own noise, ``odom_*`` or the
            velocity errors, propagated over every entry since), default 3 (three standard
            deviations); 0: unbounded, as GMapping's ``optimize``. Grisetti et al. (2007) sample
            the improved proposal ``p(z | m, x) p(x | x', u)`` by matching inside the motion
            model's meaningful area, taking the motion model as flat there; GMapping's code climbs
            the scan score alone and on a corridor that looks alike along its axis walks out of
            that area (single-step heading jumps of 16-27 deg where the odometry turned < 1.5 deg
            on freiburg-079 and fhw). Not applied at entry 0, while relocalising, or at an odometry
            gap search (:mod:`magslam_warp.kernels.motion_prior`).
        match_motion_bound_axes: What the bound constrains: ``"heading"`` (default), the yaw
            alone against its own standard deviation, or ``"pose"``, x, y and yaw together. A
            bound is right only where the motion model's support holds the true motion: measured on
            the four shared CARMEN logs (``benchmarks/motion_support.py``, the reference's motion
            between processed scans against GMapping's odometry model), the heading falls beyond 3
            sigma on 0 / 0 / 1.0 / 0 % of the steps (csail / fhw / freiburg-079 / seattle), the
            pose on 8.1 / 2.4 / 13.9 / 0.4 % (the lateral term, ``0.3 srr`` per metre, is too tight
            for real odometry and freiburg-079's is 7 % short), so the pose bound cuts the climb's
            legitimate corrections (freiburg-079, particle design, 8 seeds: median 7.9 m against
            4.93 m unbounded), while the failure it is for, single-step heading jumps onto a
            look-alike, is a rotation.
        match_motion_weight: With the bound, the log-weight also takes the motion model's
            log-density at the matched pose, minus half its squared Mahalanobis distance (default
            False): the improved proposal's weight ``eta = integral p(z | m, x) p(x | x', u) dx``
            ~ ``p(z | m, x*) p(x* | x', u)`` (Grisetti et al. 2007), of which GMapping keeps only
            the first factor. Off by default because it measured worse: the matched
            log-likelihood enters tempered (``match_gain * particle_count``) and the motion term
            does not, so the term (a few nats between particles, mostly from where each particle's
            own draw landed) outweighs the scan and selects particles for being near their
            odometry; fhw, particle design, seeds 0-4: 0.181 0.309 8.214 4.915 0.152 m against
            0.170 0.229 0.169 0.158 0.249 m with the (pose) bound alone.
        match_degeneracy: After the climb, along the direction the scan constrains least, take the
            information-weighted mean of the climbed translation and the particle's motion-model draw
            (default False; the particle design, :data:`PARTICLE_DESIGN`, sets True since session 10;
            the scan-matched proposal, where the run's motion prior is on, see ``match_motion_bound``).
            Along a corridor the walls fit anywhere along its axis, but the map behind the robot is
            denser than ahead of it (grazing beams mark a far wall only every metre or two), so
            GMapping's climb, which takes any gain, walks back along the axis: on a bare simulated
            80 m corridor driven there and back (``benchmarks/corridor_drift.py sim``, 10 seeds) the
            estimate comes out 4-18 m short over 157 m (odometry -4 to +5 m) and 3 seeds of 10 end
            worse than their odometry. Per particle (kernels/scanmatch.py ``degeneracy_remap``) the
            scan's information is the point-to-line fit's, ``sum n n^T`` over the matched beams
            (``n`` the hit surface's normal, from the beam's neighbours) times the matched
            log-likelihood's curvature per beam, 2 / ``match_likelihood_sigma``; the motion model's is
            its propagated covariance's translation block (the ``odom_*`` noise); along the weakest
            direction the particle moves to their Gaussian product, and keeps the climbed pose's
            score and likelihood (the improved proposal's weight is the likelihood around its mode,
            whatever sample is drawn from it). Zhang, Kaess & Singh (2016) keep the prediction along
            degenerate directions; Grisetti et al. (2007) sample the product of the scan likelihood
            and the motion model: this is that product along the weakest direction only (along the
            others the climb's mode stands, as in GMapping). Measured with session 9's default
            (BENCHMARKS.md, *The degeneracy remap on session 9's default*): the bare corridor's median
            ATE 1.87 -> 0.53 m (odometry 6.57), no seed of 10 worse than odometry (3 before), the
            shortfall -4..-18 m -> -5.5..+2.2 m; the four CARMEN logs' medians over 10 seeds csail
            0.167 -> 0.138 m (GMapping 0.163), fhw 0.164 -> 0.160, seattle 0.089 -> 0.089 (largest 0.157 -> 0.136),
            freiburg-079 0.106 -> 0.107. What limits it: the draw's along-track noise is GMapping's
            10 % a metre (the learned noise is the heading's only), wider than real odometry's, and
            the remap keeps it wherever the scan is degenerate: on fhw seed 5 a 22 m straight stretch
            spread the cloud to 0.9 m and, each particle consistent with its own map, to 2-3 m, and
            the weights then took a wrong mode (5.40 m, odometry 26 m; every other seed of the four
            logs below 0.22 m). With the terms taken at the remapped pose (session 7's version) fhw
            lost 2 seeds (1.87, 2.21 m): the remapped sample read as a misfit, the loop search fired at
            most scans and took a wrong closure. Weighting a beam by the map's quantisation instead
            (12 / cell_size^2, 45 times more) kept the bare corridor's drift (the laser noise in the
            normals of near beams is information enough at that weight).
        gap_search: Where the recording says the odometry fell silent for a step
            (``Recording.unobserved_motion`` beyond one first climb step, ``match_linear_step`` or
            ``match_angular_step``), search the whole window the robot's velocity limits leave open
            (a correlative search, :mod:`magslam_warp.kernels.gapsearch`) before the climb, and
            process that scan whatever the travel; the scan-matched proposal only (default True).
            The hill climb is local: a log whose odometry missed an 81-degree turn (seattle, scans
            26-27) starts the climb in a wrong basin, and every later map is built on it.
        gap_max_shift: Largest x, y half-width of that search [m] (default 2.0: 4 s of silence at
            0.5 m/s). A bound on its work, which grows with the window's area: a longer silence is
            a kidnapping, for the hijack recipe.
        motion_search: Where a climbed scan fits its map poorly (the best particle's misfit over
            ``loop_trigger``), search a correlative window around the best particle's motion
            prediction against its whole map, ``match_motion_bound`` standard deviations of the
            motion prior's covariance wide (times a per-run factor learned from the run's own
            matches, never below GMapping's coefficients; capped at ``gap_max_shift`` and a quarter
            turn), and where its best pose beats the climbed one by ``loop_margin``, move the run's
            cloud rigidly onto it and climb again (:mod:`magslam_warp.kernels.motionsearch`;
            Cartographer's real-time correlative matcher before the local refinement, Eliazar & Parr's
            learned motion noise). The scan-matched proposal with its motion bound only (default
            False). The climb's basin is about 0.15 m wide and the particles are drawn from GMapping's
            fixed odometry model: on odometry twice as noisy as csail's own no particle lands in the
            basin and every climb settles in a wrong one (BENCHMARKS.md, *Odometry worse than the
            model*). Off because it does not fix that: csail with doubled odometry noise, seeds 0-2,
            9.4 10.4 10.1 -> 23.4 9.6 3.9 m; it helps where the window holds the truth (fhw at 45 beams:
            5.2 1.9 24.2 -> 5.2 1.9 1.6 m) and moves nothing on the shared logs' seeds measured.
        motion_search_prior: Pseudo-observations of factor 1 (GMapping's coefficients) in the motion
            search's learned window factor (default 10: ten processed scans' worth, as
            ``odom_noise_prior``'s only measured value).
        loop_search: Close loops on return (:mod:`magslam_warp.kernels.loopsearch`; the
            scan-matched proposal only, both map designs): after the climb, a run whose scan fits
            its best particle's map poorly (misfit over ``loop_trigger``) searches a correlative
            window (``loop_shift``, ``loop_turn``) around that particle against its map and moves
            its whole cloud by the rigid correction to the window's best pose when that pose is
            clearly better (``loop_margin`` times the climbed score) and fits (misfit no more than
            ``loop_trigger``). The climb is local: on freiburg-079 the robot comes back along a
            corridor it mapped 800 scans before with its pose 0.5-1 m and a few degrees off the old
            walls, the climb fits the scan to the walls it has just written instead, and the
            corridor is mapped twice.
        loop_trigger: Misfit above which a run searches, ``1 - score / scored beams`` of its
            best-scoring particle (default 0.3: less than 70 % of the scan's beams' worth on walls;
            the median scan of the four CARMEN logs fits 0.91-0.95, its 5th percentile 0.54-0.77).
            The same bound is the acceptance's: a snap must make the scan fit.
        loop_margin: The window's best pose must score this many times the climbed pose
            (default 1.25): between look-alikes (a corridor, twin rooms) the two score alike and
            nothing moves; the coarse grid (0.1 m, 0.05 rad) scores below the peak it lies next
            to, so a grid pose that beats the climbed peak by a quarter lies in a better basin.
        loop_settle: The window is scored only against walls older than this many of the run's
            processed scans (default 40; 0: against every wall). After a right closure the map
            still holds the copy of the walls written from the drifted poses of the scans before
            it, beside the old walls; a pose turned off the true one can fit both and beat the
            climbed pose by the margin (freiburg-079 seed 1, scan 1391: 26 deg, 1.29x). Loop
            closers match only against the old part of the map for this reason: Karto against
            the scan chains not linked to the recent scans, Cartographer against finished
            submaps, never the active ones (``num_range_data`` 90 scans after its motion filter's
            0.2 m, about 18-36 m of travel); 40 scans at ``linear_update`` 0.5 m is 20 m.
            A wall's age is the scans since its log-odds last crossed ``occupied_threshold``
            upwards (old walls seen again keep theirs). Costs 2 bytes per cell of every map and
            one map per run (BENCHMARKS.md). With a map per particle only (``map_design``
            'particle'): on the scan-matched shared map (one map written from the cloud's mean pose)
            it lost freiburg-079's return closures (seeds 1, 2: 0.138, 0.137 -> 5.36, 4.42 m), so
            there the window is scored against every wall, as before (BENCHMARKS.md).
        loop_forget: Where a closure moves a run's cloud, take the walls younger than
            ``loop_settle`` scans out of its maps (default True). They were written from the drifted
            poses the closure corrects; left in, the next scans' climb fits them again and drags the
            pose back (freiburg-079 seed 1: 1.5 m off one scan after a right closure, 4 m ten scans
            later). A pose graph (Karto, Cartographer) moves the recent scans with the loop's
            correction; a grid map cannot tell how much of the correction each young wall carries
            (moving them all by the whole correction turned 20 m of walls by a 29 deg heading error
            that was a few scans old: freiburg-079 seed 8, 2.76 -> 7.11 m), so they are dropped and
            the next scans map what they see again from the corrected poses.
        loop_shift: The window's x, y half-width [m] (default 1.5).
        loop_turn: The window's yaw half-width [rad] (default 0.5, about 29 deg).
        grid_margin: Smallest margin for drift beyond odometry's farthest point from the start [m]
            (default 5.0); see :mod:`magslam_warp.engine.grid`.
        grid_drift_ratio: How much further from the start than odometry says the robot may be,
            per metre travelled [1] (default 0.1: covers a 7 % odometry scale error, as freiburg-079 has, plus some heading drift). The grid is
            a square around the start that reaches odometry's farthest point plus
            max(grid_margin, ratio x distance travelled), plus the ray-cast range.
        grid_max_cells: Largest occupancy grid per run [cells] (default 16,000,000).
        exact_odometry: The odometry motion model (and its prior, and the grid's extent) composes the
            recording's exact odometry increments (``Recording.odometry``, which the CARMEN reader keeps
            from its laser lines' odometry poses where the control's arcs miss them) instead of each
            step's (dt, speed, turn rate) arc (default False). An arc keeps a move's turn and chord but
            points the chord along the mid heading, so a robot that drives and turns between two scans
            ends off it: on csail (~1 m a scan) by 0.19 m at the 95th percentile, 0.62 m with every 2nd
            scan dropped, against the model's 0.03 m/m lateral sigma. GMapping's motion model takes the
            odometry pose difference itself. Measured (BENCHMARKS.md, *Other sensors and scan rates*, 3
            seeds): half the scan rate, csail median 14.5 -> 0.86 m, fhw 0.58 -> 0.31 m; the unmodified
            csail, fhw and seattle within their seed spread; but freiburg-079, whose arcs already match
            its odometry (0.012 m p95), lost the return on 4 of 6 seeds (seeds 0-5: 0.14-0.20 m ->
            4.101 3.399 0.145 0.137 1.457 3.086 m), which was its odometry's lost reversing
            (``odometry_sign``), not the increments. The particle design (:data:`PARTICLE_DESIGN`)
            sets it since session 9: on top of the scans' signs and the learned heading noise, ten
            seeds of each CARMEN log are not told apart from the arcs' (median / largest csail 0.167 /
            0.252 against 0.148 / 0.181 m, over 30 seeds 0.155 against 0.149 m, Mann-Whitney p ~ 0.6;
            fhw 0.164 / 0.262 against 0.164 / 0.232; seattle 0.102 / 0.138 against 0.102 / 0.119;
            freiburg-079 0.106 / 0.110 against 0.105 / 0.113) and half the scan rate no longer fails
            (seeds 0-2: csail median 11.146 -> 0.595 m, fhw 2.873 -> 0.538 m; BENCHMARKS.md, *Half the
            scan rate on the current default*). The FilterConfig default stays False: the paper's filter uses the
            velocity model, which composes the arcs either way.
        odometry_sign: ``"auto"`` (default): where the recording's odometry never moves backwards (a
            driver that reports the speed's magnitude; freiburg-079's, which drives forward where its
            robot backs up in 168 steps), each step's sign is decided by its scans: a step is reversed
            where its scan pair fits the reversed move clearly better than the logged one
            (:mod:`magslam_warp.engine.odometry_sign`). Odometry that moves backwards anywhere has a sign
            and is composed as logged, as is every log whose scans cannot tell (the median scan pair
            fits its logged move on less than half its readings). ``"logged"``: always as logged.
            Measured (BENCHMARKS.md, *Odometry without a sign*): freiburg-079, particle design, 10
            seeds: median 0.161 -> 0.107 m, largest 4.567 -> 0.116 m (an oracle with the reference's
            signs: 0.109 / 0.116); csail and fhw (their odometry moves backwards) and seattle and the
            simulated logs (nothing reversed) are bit-identical.
        odometry_sign_margin: With ``odometry_sign`` ``"auto"``, the reversed move must explain
            this fraction of the scan pair's valid readings more than the logged one (default 0.1;
            freiburg-079's return, scans 1372-1402, scores 0.13-0.80 better reversed; 2 of its 3690
            steps that the reference has clearly forward score above 0.1).
        graph: Capture the step once and replay it (default True): a CUDA graph on CUDA devices,
            Warp's CPU graph (recorded launches replayed in C++) on the CPU; the results are the
            same either way, only the launch overhead differs.
    """

    particle_count: int = 200
    hijack_particle_count: int = 3000
    reloc_iterations: int = 150
    reloc_convergence_spread: float = 0.25
    reloc_min_iterations: int = 60
    reloc_min_travel: float = 0.0
    reloc_min_turn: float = 0.0
    reloc_noise_scale: float = 12.0
    reloc_temperature_scale: float = 4.0
    reloc_laser_tolerance: float = 0.4
    reloc_mag_temperature_scale: float = 1.0
    reloc_resample_ess_ratio: float = 1.0
    reloc_scan_match: bool = True
    reloc_global_search: bool = False
    reloc_search_step: float = 0.3
    reloc_search_yaw_step: float = 0.05
    reloc_search_candidates: int = 128
    reloc_search_uniform: float = 0.1
    hijack_free_threshold: float = -3.0
    speed_error: float = 0.03
    speed_error_ratio: float = 0.1
    turn_rate_error: float = 0.05
    turn_rate_error_ratio: float = 0.1
    compass_error: float = 0.7
    laser_model: str = "count"
    laser_tolerance: float = 0.15
    laser_temperature: float = 1.5
    beam_temperature: float = 4.0
    beam_sigma: float = 0.1
    beam_lambda_short: float = 0.5
    beam_z_hit: float = 0.8
    beam_z_short: float = 0.05
    beam_z_max: float = 0.05
    beam_z_rand: float = 0.1
    beam_stride: int = 4
    max_range: float = 8.0
    cell_size: float = 0.1
    log_odds_occupied: float = 0.85
    log_odds_free: float = -0.4
    log_odds_min: float = -4.0
    log_odds_max: float = 4.0
    occupied_threshold: float = 0.0
    free_clear_limit: float = 4.0
    map_beam_stride: int = 1
    mag_cell_size: float = 0.2
    mag_sigma: float = 1.0
    mag_unknown_score: float = -0.5
    mag_fill_radius: float = 0.6
    resampler: str = "systematic"
    resample_ess_ratio: float = 1.0
    map_design: str = "shared"
    proposal: str = "none"
    motion_model: str = "velocity"
    odom_srr: float = 0.1
    odom_srt: float = 0.2
    odom_str: float = 0.1
    odom_stt: float = 0.2
    odom_noise_prior: float = 0.0
    linear_update: float = 0.0
    angular_update: float = 0.0
    usable_range: float = 0.0
    match_kernel_size: int = 1
    match_score_sigma: float = 0.05
    match_likelihood_sigma: float = 0.075
    match_beam_skip: int = 0
    match_linear_step: float = 0.05
    match_angular_step: float = 0.05
    match_iterations: int = 5
    match_minimum_score: float = 0.0
    match_gain: float = 3.0
    match_motion_bound: float = 3.0
    match_motion_weight: bool = False
    match_motion_bound_axes: str = "heading"
    match_degeneracy: bool = False
    gap_search: bool = True
    gap_max_shift: float = 2.0
    motion_search: bool = False
    motion_search_prior: float = 10.0
    loop_search: bool = True
    loop_trigger: float = 0.3
    loop_margin: float = 1.25
    loop_settle: int = 40
    loop_forget: bool = True
    loop_shift: float = 1.5
    loop_turn: float = 0.5
    grid_margin: float = 5.0
    grid_drift_ratio: float = 0.1
    grid_max_cells: int = 16_000_000
    exact_odometry: bool = False
    odometry_sign: str = "auto"
    odometry_sign_margin: float = 0.1
    graph: bool = True

    def __post_init__(self) -> None:
        self.validate()

    def replace(self, **changes) -> "FilterConfig":
        """A copy with some fields changed (validated); an unknown field is a MagslamError."""
        names = {f.name for f in dataclasses.fields(self)}
        bad = sorted(set(changes) - names)
        if bad:
            raise MagslamError(f"FilterConfig: unknown field(s) {', '.join(bad)}")
        return dataclasses.replace(self, **changes)

    def validate(self) -> None:
        """Raise MagslamError naming the first bad field."""
        def number_ok(v) -> bool:
            return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        def need(ok: bool, name: str, what: str) -> None:
            if not ok:
                raise MagslamError(f"FilterConfig: {name} = {getattr(self, name)!r}: {what}")

        for f in dataclasses.fields(self):      # the kernels take float32: a finite value beyond it is inf there
            value = getattr(self, f.name)
            if type(f.default) is float and isinstance(value, (int, float)) and not isinstance(value, bool):
                need(not (math.isfinite(value) and abs(value) > FLOAT32_MAX), f.name,
                     f"must fit float32 (at most {FLOAT32_MAX:.7g} in size)")
        for name in ("particle_count", "hijack_particle_count", "beam_stride", "map_beam_stride", "grid_max_cells"):
            value = getattr(self, name)
            need(isinstance(value, int) and not isinstance(value, bool) and value >= 1, name, "must be an integer >= 1")
        need(isinstance(self.reloc_min_iterations, int) and not isinstance(self.reloc_min_iterations, bool)
             and 0 <= self.reloc_min_iterations, "reloc_min_iterations",
             "must be an integer >= 0")
        for name in ("reloc_min_travel", "reloc_min_turn"):
            value = getattr(self, name)
            need(isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                 and value >= 0, name, "must be >= 0 (0: no minimum)")
        need(self.hijack_particle_count >= self.particle_count, "hijack_particle_count", "must be >= particle_count")
        need(self.hijack_particle_count <= 1_000_000, "hijack_particle_count", "must be <= 1,000,000")
        need(isinstance(self.reloc_iterations, int) and not isinstance(self.reloc_iterations, bool)
             and self.reloc_iterations >= 1, "reloc_iterations",
             "must be an integer >= 1")
        for name in ("reloc_convergence_spread", "speed_error", "speed_error_ratio", "turn_rate_error",
                     "turn_rate_error_ratio", "compass_error", "grid_margin", "grid_drift_ratio", "beam_z_short",
                     "beam_z_max", "odom_srr", "odom_srt", "odom_str", "odom_stt", "linear_update",
                     "angular_update", "usable_range"):
            value = getattr(self, name)
            need(isinstance(value, (int, float)) and math.isfinite(value) and value >= 0, name, "must be >= 0")
        for name in ("reloc_noise_scale", "reloc_temperature_scale", "reloc_laser_tolerance", "reloc_mag_temperature_scale", "reloc_resample_ess_ratio", "laser_tolerance",
                     "laser_temperature", "beam_temperature", "beam_sigma",
                     "beam_lambda_short", "beam_z_hit", "beam_z_rand", "max_range", "cell_size", "log_odds_occupied",
                     "free_clear_limit", "mag_cell_size", "mag_sigma", "mag_fill_radius", "resample_ess_ratio"):
            value = getattr(self, name)
            need(isinstance(value, (int, float)) and math.isfinite(value) and value > 0, name, "must be > 0")
        need(self.log_odds_free < 0, "log_odds_free", "must be < 0")
        need(isinstance(self.graph, bool), "graph", "must be True or False")
        need(isinstance(self.exact_odometry, bool), "exact_odometry", "must be True or False")
        need(self.odometry_sign in ODOMETRY_SIGN_NAMES, "odometry_sign",
             f"choose one of {', '.join(ODOMETRY_SIGN_NAMES)}")
        need(isinstance(self.odometry_sign_margin, (int, float)) and not isinstance(self.odometry_sign_margin, bool)
             and math.isfinite(self.odometry_sign_margin) and 0 <= self.odometry_sign_margin < 1,
             "odometry_sign_margin", "must be in [0, 1)")
        need(isinstance(self.reloc_scan_match, bool), "reloc_scan_match", "must be True or False")
        need(isinstance(self.reloc_global_search, bool), "reloc_global_search", "must be True or False")
        for name in ("reloc_search_step", "reloc_search_yaw_step"):
            value = getattr(self, name)
            need(isinstance(value, (int, float)) and math.isfinite(value) and value > 0, name, "must be > 0")
        need(self.reloc_search_yaw_step <= 0.5, "reloc_search_yaw_step", "must be <= 0.5 rad")
        need(isinstance(self.reloc_search_candidates, int) and not isinstance(self.reloc_search_candidates, bool)
             and 1 <= self.reloc_search_candidates <= 4096, "reloc_search_candidates", "must be an integer in 1..4096")
        need(isinstance(self.reloc_search_uniform, (int, float)) and math.isfinite(self.reloc_search_uniform)
             and 0 <= self.reloc_search_uniform <= 1, "reloc_search_uniform", "must lie in [0, 1]")
        need(not self.reloc_global_search or self.proposal == "scanmatch" or self.laser_model == "count",
             "reloc_global_search", "needs the scan-matched proposal or the count laser model")
        need(isinstance(self.gap_search, bool), "gap_search", "must be True or False")
        need(isinstance(self.motion_search, bool), "motion_search", "must be True or False")
        need(number_ok(self.motion_search_prior) and self.motion_search_prior > 0, "motion_search_prior",
             "must be a finite number > 0")
        need(isinstance(self.match_motion_weight, bool), "match_motion_weight", "must be True or False")
        need(isinstance(self.match_degeneracy, bool), "match_degeneracy", "must be True or False")
        need(self.match_motion_bound_axes in ("pose", "heading"), "match_motion_bound_axes",
             "choose one of pose, heading")
        need(isinstance(self.gap_max_shift, (int, float)) and math.isfinite(self.gap_max_shift)
             and self.gap_max_shift > 0, "gap_max_shift", "must be > 0")
        need(isinstance(self.loop_search, bool), "loop_search", "must be True or False")
        number = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)  # noqa: E731
        need(number(self.loop_trigger) and 0 <= self.loop_trigger < 1, "loop_trigger", "must be in [0, 1)")
        need(number(self.loop_margin) and self.loop_margin >= 1, "loop_margin", "must be a finite number >= 1")
        need(isinstance(self.loop_forget, bool), "loop_forget", "must be True or False")
        need(isinstance(self.loop_settle, int) and not isinstance(self.loop_settle, bool)
             and 0 <= self.loop_settle <= 30000, "loop_settle", "must be an integer in 0..30000")
        for name in ("loop_shift", "loop_turn"):
            need(number(getattr(self, name)) and getattr(self, name) > 0, name, "must be a finite number > 0")
        need(self.loop_turn <= math.pi, "loop_turn", "must be <= pi")
        need(number(self.odom_noise_prior) and self.odom_noise_prior >= 0, "odom_noise_prior",
             "must be a finite number >= 0 (0: GMapping's fixed model)")
        need(isinstance(self.mag_unknown_score, (int, float)) and math.isfinite(self.mag_unknown_score)
             and self.mag_unknown_score <= 0, "mag_unknown_score", "must be a finite number <= 0")
        need(self.log_odds_min < self.occupied_threshold < self.log_odds_max, "occupied_threshold",
             "must lie strictly between log_odds_min and log_odds_max")
        need(isinstance(self.hijack_free_threshold, (int, float)) and self.log_odds_min < self.hijack_free_threshold
             <= self.log_odds_max, "hijack_free_threshold", "must lie in (log_odds_min, log_odds_max]")
        need(self.laser_model in LASER_MODEL_NAMES, "laser_model", f"choose one of {', '.join(LASER_MODEL_NAMES)}")
        need(self.resampler in RESAMPLER_NAMES, "resampler", f"choose one of {', '.join(RESAMPLER_NAMES)}")
        need(self.mag_cell_size >= self.cell_size, "mag_cell_size", "must be >= cell_size")
        for name in ("match_kernel_size", "match_iterations"):
            value = getattr(self, name)
            need(isinstance(value, int) and not isinstance(value, bool) and 1 <= value <= 8, name,
                 "must be an integer in 1..8")
        need(isinstance(self.match_beam_skip, int) and not isinstance(self.match_beam_skip, bool)
             and self.match_beam_skip >= 0, "match_beam_skip", "must be an integer >= 0")
        for name in ("match_score_sigma", "match_likelihood_sigma", "match_linear_step", "match_angular_step",
                     "match_gain"):
            value = getattr(self, name)
            need(isinstance(value, (int, float)) and math.isfinite(value) and value > 0, name, "must be > 0")
        need(isinstance(self.match_minimum_score, (int, float)) and math.isfinite(self.match_minimum_score)
             and self.match_minimum_score >= 0, "match_minimum_score", "must be >= 0")
        need(isinstance(self.match_motion_bound, (int, float)) and not isinstance(self.match_motion_bound, bool)
             and math.isfinite(self.match_motion_bound) and self.match_motion_bound >= 0, "match_motion_bound",
             "must be >= 0 (0: unbounded)")
        need(self.map_design in MAP_DESIGN_NAMES, "map_design", f"choose one of {', '.join(MAP_DESIGN_NAMES)}")
        need(self.proposal in PROPOSAL_NAMES, "proposal", f"choose one of {', '.join(PROPOSAL_NAMES)}")
        need(self.motion_model in MOTION_MODEL_NAMES, "motion_model",
             f"choose one of {', '.join(MOTION_MODEL_NAMES)}")
        need(self.map_design == "shared" or self.particle_count <= 4096, "particle_count",
             "must be <= 4096 with map_design 'particle' (one map per particle)")

    @property
    def maps_per_run(self) -> int:
        """Occupancy and magnetic maps per run: 1 (shared) or ``particle_count`` (particle)."""
        return 1 if self.map_design == "shared" else self.particle_count


PARTICLE_DESIGN = {
    "map_design": "particle",
    "proposal": "scanmatch",
    "particle_count": 30,
    "motion_model": "odometry",
    "resample_ess_ratio": 0.5,
    "linear_update": 0.5,
    "angular_update": 0.5,
    "reloc_scan_match": False,
    "reloc_noise_scale": 1.0,
    "reloc_global_search": True,
    "reloc_min_iterations": 0,
    "reloc_min_travel": 1.5,
    "odom_noise_prior": 10.0,
    "exact_odometry": True,
    "match_degeneracy": True,
}
"""What ``--map particle`` selects: GMapping's filter (Grisetti, Stachniss & Burgard 2007, as
openslam_gmapping and ROS slam_gmapping run it): a map per particle, the scan-matched proposal,
30 particles, the odometry motion model (srr, srt, str, stt = 0.1, 0.2, 0.1, 0.2) composing the
odometry's own pose differences between scans where the recording keeps them (``exact_odometry``,
GMapping's ``drawFromMotion(p, pnew, pold)``: a (speed, turn rate) arc misses a move that drives and
turns between two scans, by metres at half csail's scan rate), selective
resampling at ESS < 0.5 N, and a scan processed after 0.5 m or 0.5 rad of odometry (GMapping's
linearUpdate, angularUpdate; ROS's defaults are 1.0 m and 0.5 rad), with the heading noise of the
draw learned per run from its own matches (``odom_noise_prior`` 10, Eliazar & Parr 2004; GMapping's
coefficients are its prior), and along the direction a scan constrains least the particle keeping its
motion draw rather than the climb's (``match_degeneracy``, Zhang, Kaess & Singh 2016's remapping: GMapping's
climb drives a long bare corridor short); see the FilterConfig fields for why each matters on real logs. After a hijack (which GMapping does not handle) the relocalising cloud
is scored by the likelihood field at its sampled poses without climbing (``reloc_scan_match``
False, as AMCL's global localisation), at a tenth of the climbing version's CPU time; it is seeded by
the global search at the reappearance (``reloc_global_search``) and moved by the odometry model's own
noise (``reloc_noise_scale`` 1: 12 times GMapping's per-metre noise scattered every cloud on logs that
scan every metre); a converged cloud ends its relocalisation once the robot has driven 1.5 m
(``reloc_min_travel``; 60 scans were 1.4 m of the simulated corridor but 50-60 m of a CARMEN log).
Injected hijacks on three CARMEN logs, 2 seeds: 18/18 relocalised (session 9's default and with the remap; 12/18 with the 60-scan minimum);
hallway-elevator's marked hijack, 10 seeds: laser + magnetic 10/10 (median 7 iterations with the remap, 9 before), laser alone
10/10, every one only when the 150-iteration window ends (BENCHMARKS.md, issue 11 item 6 and
*Injected hijacks on real logs*)."""

SHARED_DESIGN = {f.name: f.default for f in dataclasses.fields(FilterConfig)
                 if f.name in PARTICLE_DESIGN}
"""What ``--map shared`` selects: the paper's filter, the FilterConfig defaults."""


def design_config(map_design: str | None = None, proposal: str | None = None,
                  base: "FilterConfig | None" = None) -> FilterConfig:
    """``base`` (default: FilterConfig()) with a design's settings, then a proposal, applied.

    Args:
        map_design: ``"shared"`` (:data:`SHARED_DESIGN`), ``"particle"`` (:data:`PARTICLE_DESIGN`)
            or None (keep ``base``'s).
        proposal: ``"none"``, ``"scanmatch"`` or None (the design's).

    Raises:
        MagslamError: For an unknown design or proposal.
    """
    config = FilterConfig() if base is None else base
    if map_design is not None:
        if map_design not in MAP_DESIGN_NAMES:
            raise MagslamError(f"unknown map design {map_design!r}; choose one of {', '.join(MAP_DESIGN_NAMES)}")
        preset = PARTICLE_DESIGN if map_design == "particle" else SHARED_DESIGN
        config = config.replace(**preset, hijack_particle_count=max(config.hijack_particle_count,
                                                                    preset["particle_count"]))
    if proposal is not None:
        if proposal not in PROPOSAL_NAMES:
            raise MagslamError(f"unknown proposal {proposal!r}; choose one of {', '.join(PROPOSAL_NAMES)}")
        config = config.replace(proposal=proposal)
    return config
