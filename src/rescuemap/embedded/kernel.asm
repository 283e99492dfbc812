; ===========================================================================================================
; rescuemap embedded mapping kernel, for the emulated 32-bit integer-only CPU (thesis 3.5; SPEC §7).
;
; One reading in, the map store updated: the sonar's cone or the IR's line is built voxel by voxel in fixed
; point, each voxel gets its P(occupied) from the three-region model (SPEC §3), and is fused into the point
; store with the Bayesian update of formula 4. The desktop kernel it mirrors is rescuemap.sensor_model.
;
; Entry points (the host writes the peripherals first, then calls one of them):
;   store_init      once, before the first reading: empties the point store.
;   sonar_reading   reads `sonar`, the pose and the PTZ angles; updates the store with the cone.
;   ir_reading      reads `ir`, the pose and the PTZ angles; updates the store with the line.
;
; NUMBERS. Every word is a 32-bit integer. Reals are Q16.16: x is held as round(x * 65536) (literal `0.5q`).
;   * The pose peripherals are Q16.16 metres and radians; the transform works in metres.
;   * The cone and the line work in VOXEL UNITS: a length in metres times INVRES (= 1/resolution, a Q16.16
;     constant; exact for 0.02 m and 0.01 m). Voxel (i, j, k) has its centre at (i + 0.5, j + 0.5, k + 0.5)
;     exactly, so the grid never drifts; a voxel unit is 2^-16 voxel precise (1.5e-7 m at 0.01 m).
;   * Probabilities are Q16.16 (1.0 = 65536). Stored ones are saturated to [PMIN, PMAX] = [2^-16, 1 - 2^-16]
;     so that formula 4 never divides by zero and a voxel never sticks at exactly 0 or 1.
;   * The model is affine in the mean m of its two terms, in both of its forms (SPEC §3 and the desktop's
;     bounded option): Region II P = F2 - m / 2^(SSH-1), Region I P = OCC0 + m OCC / 2^(SSH-1), with
;       the book's     SSH 1, F2 1,   OCC max_occupied,         OCC0 0    (P = 1 - m,   m max_occupied)
;       the bounded    SSH 2, F2 1/2, OCC 2 max_occupied - 1,   OCC0 1/2  (P = (1 - m)/2, 1/2 + m (max_occ - 1/2))
;     so one instruction sequence serves both: the host picks the constants (KernelConfig.bounded), and the
;     halving of the bounded form is folded into the one flooring shift of the mean.
;   * The spread model (the desktop's `spread`) is the bounded form whose cone keeps 1/n of Region I's odds in
;     favour, n = 1 + (A sin(beta) / footprint)^2, constant per reading. With x = P - 1/2 of the bounded
;     form, the odds 1 + (odds - 1)/n are those of P = 1/2 + x / (n - 2 (n - 1) x): one division a voxel,
;     none by 1 - P. rd_cone forms NN = n and N2 = 2 (n - 1) from SPQ = sin(beta) / footprint (1/m), and
;     cone_region1 always runs the step: with SPQ = 0 (the book's, bounded) NN = 1 and N2 = 0, and the
;     step returns x exactly (divq by 1 is exact). So the three forms execute the same instructions. A
;     line is the bounded form (n = 1, as the desktop's spread on a line).
;   * The spread model without the free fall-off (the desktop's Spread(free_falloff=False)): a cone's Region II
;     takes the axis's angular term 1, as a line does, so its P needs neither alpha nor the angular term.
;     cone_voxel sends a voxel below FLATLIM to cone_region2_flat before atan2; FLATLIM = ALO & FLAT2 is set
;     once a reading, FLAT2 = -1 (all bits: FLATLIM = ALO) without the fall-off, else 0 (no r < 0: every
;     voxel goes to cone_model as before, with the same count of instructions: the test replaces the call).
;   * Rounding: mulq/divq/sqrtq/hyp/trig round to nearest (see isa.py); shr floors (the half of the two model
;     terms too: within 1 ulp). Saturation: mulq, divq, hyp, trig saturate to 32 bits.
;
; THE POINT STORE (thesis 3.6.3 keeps one ordered, two-way linked list searched by binary search of an index of
; every 16th point; that index is rebuilt after every reading that inserts, 2.25 instructions per STORED point,
; so a store holding a map pays millions per reading). Here the same ordered list is cut into COLUMNS: the
; points of one column (i, j) form their own two-way list in ascending k, and a hash table of the columns
; finds a column's list in O(1). A point lives in a slot:
;   st_key[s]  its voxel key, i NJK + j NK + k + KOFF (wrapping 32-bit arithmetic): the mixed-radix number
;              KLO + ((i - imin) NJ + (j - jmin)) NK + (k - kmin), for i, j, k within the host's key box
;              (KernelConfig.key_box); keys sort like (i, j, k), the desktop's order. Bit fields would need
;              11 bits an axis at 0.01 m (a beam reaches 530 voxels each way), 33 in all; the box itself has
;              about 2^32 cells, so a mixed radix fits one word. KLO leaves 2^16 keys free above the head
;              (and below the tail) so that a column's widened run, which may start or end a few voxels
;              outside the box, never wraps around.
;   st_p[s]    its P(occupied), Q16.16
;   st_next[s], st_prev[s]   the column's list in ascending key order
; so 4 words a point. Each column starts at a sentinel slot of its own (key -2^31, below every key; its st_prev
; is the column's last point, so a search may start from either end) and ends at the shared tail (slot 1, key
; 2^31 - 1); slot 2 (SCRS) is the sentinel of a column not yet stored, so that a
; search needs no special case: the column is created (its sentinel slot and hash entry) when its first point
; is inserted. The hash table: hkey[h] the column's key colkey = i NJK + j NK + KOFF (-2^31: free), hslot[h] its
; sentinel's slot, HCAP entries (a power of two) filled to at most COLCAP = HCAP / 2, linear probing from the
; top bits of colkey times 2654435761 (Knuth's multiplicative hash). Every key of a column lies strictly between
; its sentinel's and the tail's, so walking a column in either direction stops at its ends with no test
; but the key's. Reading the lists column by column in ascending colkey gives exactly the ordered list of the
; thesis (the host sorts the columns; the contents and their order are unchanged).
; A reading seeks each cone column once (one hash look-up), then merges its run of voxels into the column's
; list with a cursor (a merge walk: one step per point passed, none for a voxel inserted before the cursor's
; next point); the line seeks each voxel, keeping the cursor while it stays in one column (walking back when
; the keys descend, as a line straight down does). Nothing is done per stored point: no index to rebuild.
;
; FUNCTION NAMES carry the cost category the report uses: xf_ transform, cone_ / line_ geometry and model,
; srch_ search (the column look-up and the merge walk), upd_ update (formula 4 and insertion), rd_ reading setup.
; ===========================================================================================================
.strict

; ---- parameters (the host may override any .const with assemble(defines=...)) ----
.const CAP 65536            ; store capacity in slots: points and one sentinel per column
.const HCAP 16384           ; hash table entries (a power of two); HMASK = HCAP - 1, HSH = 32 - log2(HCAP)
.const HMASK 16383
.const HSH 18
.const COLCAP 8192          ; columns at most: HCAP / 2, so that a probe sequence stays short
.const HMUL -1640531535     ; 2654435761 (Knuth's multiplicative hash) as a signed word
.const SCRS 2               ; the sentinel slot of a column not stored yet
.const INVRES 50q           ; 1 / resolution (1/m), Q16.16: 50 for 0.02 m
.const RMAX 5q              ; R, max range (m)
.const EMAX 0.05q           ; E(R), the error at max range (m); E(d) = EMAX * d / RMAX
.const COTB 22.9q           ; cot(beta), beta = half the beam angle (host sets it from the sensor spec)
.const INVB 22.9q           ; 1 / beta (1/rad)
.const TANB 0.0437q         ; tan(beta)
.const SINB 0.0436q         ; sin(beta)
.const COSB 0.999q          ; cos(beta)
.const MAXOCC 0.98q         ; cap of Region I (Murphy's 0.98)
.const SSH 1                ; the model (see NUMBERS): the book's by default, the host sets the bounded form
.const NRK 0                ; a no-return's weight is 2^-NRK (bounded form only: its Region II is 1/2 - m/2^(SSH-1+NRK))
.const F2 65536
.const OCC 0.98q
.const OCC0 0
.const SPQ 0                ; the spread model's sin(beta) / footprint (1/m, Q16.16); 0: no spread (n = 1)
.const FLAT2 0              ; -1: a cone's Region II takes angular term 1 (spread without the free fall-off); 0: not
.const LBS 1q               ; a line's Region I is |r - A| <= LBS E (spread's line_band_share; 1q: the whole band)
.const NJK 1638125          ; the key box (the host sets it from KernelConfig.key_box; here 0.02 m's): NJ NK
.const NK 625               ; NK, voxels along z in the box
.const KOFF -655299         ; KLO - imin NJK - jmin NK - kmin, wrapped to 32 bits
.const KHEAD -2147483648    ; the head sentinel's key, below every key
.const IMIN -1310q          ; the box in voxel units (Q16.16): lowest and highest index on each axis
.const IMAX 1310q
.const JMIN -1310q
.const JMAX 1310q
.const KMIN -312q
.const KMAX 312q
.const PRIOR 0.98q          ; P_-1 of a voxel never seen (the thesis: max_occupied)
.const PTZX 0.30q           ; PTZ origin in base_link (m)
.const PTZY 0q
.const PTZZ 0.145q
.const SONAR_MX 0.06q       ; sonar origin in ptz_tilt (m); it looks along +x
.const SONAR_MZ 0.01q
.const IR_MX 0.06q          ; IR origin in ptz_tilt (m)
.const IR_MZ -0.01q
.const ONE 65536
.const HALF 32768
.const PMIN 1
.const PMAX 65535
.const BIG 2147483647
.const QSH 2                ; lengths / 2^QSH voxels in the column quadratic (host: 2 up to 0.01 m)
.const TCAP 1073741824      ; cap of a line's t_delta (16384 voxels): keeps t_max + t_delta inside 32 bits
.const AUNK 16              ; |A2| <= 16 ulp: its sign is not known (A2 carries ~6 ulp of rounding)
.const NAUNK -16
.const ADELTA 8             ; the rounding allowed for A2 in the root qq / A2
.const HSMALL 4q            ; columns nearer the apex than this (voxels): no quadratic (see cone_near)
.const NEARC 0.01q          ; smallest coefficient of a linear bound in cone_near
.const REFA 0.02q           ; |A2| below this: runs are refined by the exact test (cone_refine)
.const GREF 0.01q           ; ga at least this: u2 is accurate to a fraction of a voxel (cone_refine)
.const REFMIN 16            ; runs of at most this many voxels are scanned as they are
.const NOKIN -99999
.const GTOL -8              ; ga above -8 ulp may be >= 0 (ga is within ~3 ulp)
.const GERR 8               ; the rounding allowed for ga in sD
.const WIDEN 1q             ; the run of a column is widened by 1 voxel each side; the exact test decides
.const NPRIOR 0.02q         ; 1 - PRIOR

; ---- the point store ----
.space st_key CAP+3
.space st_p CAP+3
.space st_next CAP+3
.space st_prev CAP+3
.space hkey HCAP
.space hslot HCAP
.var st_n ncol cur st_full st_range captot capm1 lim_lo lim_hi
.var KEYB PB NXB PVB HKB HSB

; ---- transform ----
.var sr cr sp cp syw cyw spa cpa st ct
.var r00 r01 r02 r10 r11 r12 r20 r21 r22
.var v0 v1 v2 o0 o1 o2 t1 t2 t3 m mx mz
.var sx sy sz dx dy dz

; ---- reading ----
.var A E tol L ALO RV LEN PFMAX SHV NN N2 FLATLIM
; ---- cone ----
.var rho ex ey ilo ihi jlo jhi i j wx wy h hq Lq T0 K1 K2 c3 A2 c2 bh hn2 qx qy nt D sD lo hi u1 u2 hs
.var ga gb Cq qq rlo rhi DH2 DHT u2ok ka kin kt blo bhi ut t4 inside km jh tlo thi y1 y2 y3 y4
.var k0 k1 colkey key key1 u r xp c1 cc2 al tr ta s
; ---- line ----
.var cx cy cz stx sty stz tmx tmy tmz tdx tdy tdz t0 tnext t1p dcx dcy
.var OCCL A1LO T1LO ENDC ENDK seen
; ---- store access ----
.var pnew pold post num q1 q2 den ck nx nk ccol csent last lk hh hk hgo gap t

; ===========================================================================================================
; store_init: empty store: no column in the hash table; the tail (slot 1) and the sentinel of a column not stored
; yet (slot 2) end every list. Slot 0 (key -2^31) is kept as the thesis's head: nothing links to it.
store_init:
    ma st_key KEYB
    ma st_p PB
    ma st_next NXB
    ma st_prev PVB
    ma hkey HKB
    ma hslot HSB
    vm KHEAD KEYB           ; st_key[0] = -2^31
    add KEYB 1 t
    vm BIG t                ; st_key[1] = 2^31 - 1
    add KEYB SCRS t
    vm KHEAD t              ; st_key[2] = -2^31, the pending column's sentinel
    add NXB 0 t
    vm 1 t                  ; st_next[0] = 1
    add NXB 1 t
    vm 1 t                  ; st_next[1] = 1 (the tail points to itself)
    add NXB SCRS t
    vm 1 t                  ; st_next[2] = 1 (a column not stored is empty)
    add PVB 1 t
    vm 0 t                  ; st_prev[1] = 0
    mov hh 0
    wl hh HCAP init_free    ; every hash entry free
    mov st_n 3
    mov ncol 0
    mov cur SCRS
    mov ck KHEAD
    mov nx 1
    mov nk BIG
    mov ccol KHEAD
    mov st_full 0
    mov st_range 0
    add CAP 3 captot
    sub captot 1 capm1
    ret

init_free:
    add HKB hh t
    vm KHEAD t
    add hh 1 hh
    ret

; ===========================================================================================================
; Entry points.
sonar_reading:
    mov mx SONAR_MX
    mov mz SONAR_MZ
    call xf_transform
    mov A sonar
    call rd_cone
    mov ccol KHEAD          ; no cursor from an earlier reading (its pending column may be stale)
    call cone_build
    ret

ir_reading:
    mov mx IR_MX
    mov mz IR_MZ
    call xf_transform
    mov A ir
    call rd_line
    mov ccol KHEAD
    call line_build
    ret

; ===========================================================================================================
; xf_transform: sensor origin (sx, sy, sz) in voxel units and unit axis (dx, dy, dz) in world.
;   R_base = Rz(yaw) Ry(pitch) Rx(roll) (syw/cyw: sine/cosine of yaw, sp/cp pitch, sr/cr roll);
;   R_pt = Rz(pan) Ry(tilt);
;   d = R_base (R_pt e_x);  s = pose + R_base (ptz + R_pt (mx, 0, mz))   (rescuemap.frames.sensor2world)
xf_transform:
    sin pose_roll sr
    cos pose_roll cr
    sin pose_pitch sp
    cos pose_pitch cp
    sin pose_yaw syw
    cos pose_yaw cyw
    mulq cyw cp r00          ; r00 = cyw cp
    mulq cyw sp t1           ; t1 = cyw sp
    mulq t1 sr t2
    mulq syw cr t3
    sub t2 t3 r01           ; r01 = cyw sp sr - syw cr
    mulq t1 cr t2
    mulq syw sr t3
    add t2 t3 r02           ; r02 = cyw sp cr + syw sr
    mulq syw cp r10          ; r10 = syw cp
    mulq syw sp t1           ; t1 = syw sp
    mulq t1 sr t2
    mulq cyw cr t3
    add t2 t3 r11           ; r11 = syw sp sr + cyw cr
    mulq t1 cr t2
    mulq cyw sr t3
    sub t2 t3 r12           ; r12 = syw sp cr - cyw sr
    neg sp r20              ; r20 = -sp
    mulq cp sr r21          ; r21 = cp sr
    mulq cp cr r22          ; r22 = cp cr
    sin pan spa
    cos pan cpa
    sin tilt st
    cos tilt ct
    mulq cpa ct v0          ; R_pt e_x = (cpa ct, spa ct, -st)
    mulq spa ct v1
    neg st v2
    call xf_matvec
    hyp o0 o1 t1            ; normalise the axis: |d| = 1 to the last bit (t along the line is distance)
    hyp t1 o2 t1
    divq o0 t1 dx
    divq o1 t1 dy
    divq o2 t1 dz
    mulq ct mx t1           ; R_pt (mx, 0, mz) = (cpa m, spa m, ct mz - st mx), m = ct mx + st mz
    mulq st mz t2
    add t1 t2 m
    mulq cpa m t1
    add PTZX t1 v0
    mulq spa m t1
    add PTZY t1 v1
    mulq ct mz t1
    mulq st mx t2
    sub t1 t2 t3
    add PTZZ t3 v2
    call xf_matvec
    add pose_x o0 sx        ; metres ...
    add pose_y o1 sy
    add pose_z o2 sz
    mulq sx INVRES sx       ; ... to voxel units
    mulq sy INVRES sy
    mulq sz INVRES sz
    ret

; xf_matvec: (o0, o1, o2) = R_base (v0, v1, v2).
xf_matvec:
    mulq r00 v0 t1
    mulq r01 v1 t2
    add t1 t2 t1
    mulq r02 v2 t2
    add t1 t2 o0
    mulq r10 v0 t1
    mulq r11 v1 t2
    add t1 t2 t1
    mulq r12 v2 t2
    add t1 t2 o1
    mulq r20 v0 t1
    mulq r21 v1 t2
    add t1 t2 t1
    mulq r22 v2 t2
    add t1 t2 o2
    ret

; ===========================================================================================================
; rd_cone / rd_line: the reading A (metres) -> voxel units; the bands of the model.
;   cone: tol = E(A) + half a voxel (the desktop widens Region I so an ideal reading keeps a shell);
;   line: tol = E(A). L = A + tol bounds the cone (or the line's length); ALO = A - tol starts Region I.
;   A reading >= RMAX is a no-return: everything up to R is Region II (ALO = BIG), with P capped at 0.5
;   (PFMAX): a no-return is no evidence of anything solid (the desktop's rule, rescuemap.sensor_model).
;   Its weight w = 2^-NRK moves that P towards 1/2 (the desktop's 1/2 - w (1/2 - P)): in the bounded form
;   P = 1/2 - m/2, so 1/2 - w m/2 is the same subtraction with s shifted NRK bits more (SHV), at no cost per
;   voxel.
rd_common:
    mov PFMAX ONE
    mov SHV SSH
    mulq RMAX INVRES RV     ; R in voxel units
    mulq A INVRES A
    mulq A EMAX t1          ; E(A) = A * EMAX / RMAX
    divq t1 RMAX E
    ret

rd_cone:
    call rd_common
    mulq sonar SPQ t1       ; A sin(beta) / footprint, A in metres as read (spread; else 0)
    mulq t1 t1 t1           ; n - 1
    add ONE t1 NN           ; n
    add t1 t1 N2            ; 2 (n - 1)
    add E HALF tol
    add A tol L
    sub A tol ALO
    ifge A RV rd_noreturn
    and ALO FLAT2 FLATLIM   ; Region II's own path (ALO) without the fall-off, else none (0: r is never < 0)
    call rd_check
    ret

rd_line:
    call rd_common
    call rd_band
    ret

rd_band:                    ; a line of reading A and error E (voxel units) along d from s: its bands and end
    mov tol E
    mulq E LBS OCCL         ; Region I's half width: the line band share of E
    add A OCCL L
    sub A tol ALO
    sub A OCCL A1LO
    mov T1LO A1LO
    ifle OCCL 0 line_noband
    mov seen 0
    mulq A dx t1            ; the end point's voxel: floor(s + A d)
    add sx t1 t1
    shr t1 16 cx
    mulq A dy t1
    add sy t1 t1
    shr t1 16 cy
    mulq A dz t1
    add sz t1 t1
    shr t1 16 cz
    mul cx NJK ENDC
    mul cy NK t1
    add ENDC t1 ENDC
    add ENDC KOFF ENDC
    add ENDC cz ENDK
    ifge A RV line_noreturn
    call rd_check
    ret

line_noband:                ; no band (OCCL = 0): no voxel but the end point's is Region I
    mov T1LO BIG
    ret

line_noreturn:              ; all Region II up to R: no end point
    call rd_noreturn
    mov seen 1
    mov ENDK KHEAD
    ret

rd_noreturn:
    mov L RV
    mov ALO BIG
    mov PFMAX HALF          ; Region II capped at P = 0.5
    add SSH NRK SHV         ; and weighted: s shifted NRK bits more
    ret

; rd_check: the beam's bounding box, s + [min(0, L d), max(0, L d)] -+ (L tan(beta) + 1) on each axis, must
; stay inside the store's key box; else st_range = 1 and stop. (The cone is within L tan(beta) of the segment
; from s to s + L d; the voxel of margin covers the column bounds' rounding.)
rd_check:
    mulq L TANB rho
    add rho ONE rho
    mov v0 sx
    mov v1 dx
    mov lim_lo IMIN
    mov lim_hi IMAX
    call rd_axis
    mov v0 sy
    mov v1 dy
    mov lim_lo JMIN
    mov lim_hi JMAX
    call rd_axis
    mov v0 sz
    mov v1 dz
    mov lim_lo KMIN
    mov lim_hi KMAX
    call rd_axis
    ret

rd_axis:                    ; v0 origin, v1 axis component; lim_lo, lim_hi the lowest and highest index allowed
    mulq L v1 t1
    min t1 0 t2
    add v0 t2 t2
    sub t2 rho t2
    ifl t2 lim_lo rd_out
    max t1 0 t2
    add v0 t2 t2
    add t2 rho t2
    ifg t2 lim_hi rd_out
    ret

rd_out:
    mov st_range 1
    halt

; ===========================================================================================================
; cone_build: every voxel whose centre has r <= L and alpha <= beta, in ascending key order:
; columns (i, j) over the bounding box of the cone, and in each column the run of k given by the quadratic
; below, widened by one voxel each side; every voxel of the run is tested exactly (cone_voxel).
cone_build:
    mulq L TANB rho         ; radius of the cone's cap, voxel units
    mulq dx dx t1           ; x half extent of the cap: rho sqrt(1 - dx^2)
    sub ONE t1 t1
    max t1 0 t1
    sqrtq t1 t1
    mulq rho t1 ex
    mulq dy dy t1
    sub ONE t1 t1
    max t1 0 t1
    sqrtq t1 t1
    mulq rho t1 ey
    mulq L dx t1            ; cap centre x = sx + L dx
    add sx t1 t1
    sub t1 ex t2
    min sx t2 t2
    shr t2 16 ilo           ; floor to a voxel index
    sub ilo 1 ilo           ; one column of margin for rounding
    add t1 ex t2
    max sx t2 t2
    shr t2 16 ihi
    add ihi 1 ihi
    mulq L dy t1
    add sy t1 t1
    sub t1 ey t2
    min sy t2 t2
    shr t2 16 jlo
    sub jlo 1 jlo
    add t1 ey t2
    max sy t2 t2
    shr t2 16 jhi
    add jhi 1 jhi
    mulq dz dz t1           ; A2 = dz^2 - cos^2(beta), the quadratic's leading coefficient
    mulq COSB COSB c2       ; c2 = cos^2(beta)
    sub t1 c2 A2
    sub ONE t1 DH2          ; dh^2 = 1 - dz^2, dh tan(b): for the columns near the apex
    max DH2 0 DH2
    sqrtq DH2 t1
    mulq t1 TANB DHT
    shr L QSH Lq
    mov i ilo
    wle i ihi cone_slice
    ret

cone_slice:
    shl i 16 t1             ; wx = i + 0.5 - sx
    add t1 HALF t1
    sub t1 sx wx
    mov j jlo
    mov jh jhi
    abs dx t1
    ifg t1 TANB cone_slice_y
    wle j jh cone_col_step
    add i 1 i
    ret

; cone_slice_y: the rows j of slice i that can meet the cone. A cone point is s + t d + q with |q| <= t tan(b)
; and 0 <= t <= L, so on the plane x = wx: t (dx - tan b) <= wx <= t (dx + tan b), which bounds t when
; |dx| > tan b; then y - sy lies within t (dy -+ tan b) over that t range (linear in t: its ends).
cone_slice_y:
    add dx TANB t1
    sub dx TANB t2
    divq wx t1 t1
    divq wx t2 t2
    min t1 t2 tlo
    max t1 t2 thi
    max tlo 0 tlo
    min thi L thi
    ifgr tlo thi            ; the plane misses the cone: no row
    add dy TANB t1
    sub dy TANB t2
    mulq tlo t1 y1
    mulq thi t1 y2
    mulq tlo t2 y3
    mulq thi t2 y4
    min y1 y2 t1
    min t1 y3 t1
    min t1 y4 t1
    add sy t1 t1
    shr t1 16 t1
    sub t1 1 t1             ; one row of margin for rounding
    max j t1 j
    max y1 y2 t1
    max t1 y3 t1
    max t1 y4 t1
    add sy t1 t1
    shr t1 16 t1
    add t1 1 t1
    min jh t1 jh
    ret

cone_col_step:
    call cone_column
    add j 1 j
    ret

; cone_column: the run of voxels of column (i, j). The line (wx, wy, u) relative to the apex is in the double
; cone where q(u) = A2 u^2 + 2 bh u + Cq >= 0 (A2 = dz^2 - cos^2 b, bh = T0 dz, Cq = T0^2 - cos^2 b h^2,
; T0 = wx dx + wy dy, h the horizontal distance), on the front nappe, and inside the sphere |v| <= L.
; Every quantity is formed without cancellation: the quarter discriminant is
; D = cos^2 b (sin b h - |c3|)(sin b h + |c3|) with c3 = wx dy - wy dx, Cq = (T0 - cos b h)(T0 + cos b h), and
; the roots are qq / A2 and Cq / qq with qq = -(bh + sign(bh) sqrt(D)) (the stable quadratic formula).
; (sqrt(D) = cos b sqrt(ga) sqrt(gb): two square roots, so that a small ga keeps its precision.)
; Lengths are divided by QS = 2^QSH voxels here so that their products fit Q16.16 (|x| / QS < 181).
cone_column:
    shl j 16 t1             ; wy = j + 0.5 - sy
    add t1 HALF t1
    sub t1 sy wy
    hyp wx wy h             ; horizontal distance to the apex
    ifgr h L                ; the column misses the sphere
    shr wx QSH qx
    shr wy QSH qy
    shr h QSH hq
    mulq qx dx t1
    mulq qy dy t2
    add t1 t2 nt            ; nt = T0 / QS
    mulq hq hq hn2          ; (h / QS)^2
    mulq Lq Lq t1           ; sphere: |u| <= sqrt(L^2 - h^2)
    sub t1 hn2 t1
    max t1 0 t1
    sqrtq t1 hs
    neg hs lo
    mov hi hs
    mulq nt dz bh           ; bh = nt dz
    mulq wx dy t1           ; c3 = wx dy - wy dx (voxel units), the third component of v x d
    mulq wy dx t2
    sub t1 t2 c3
    mov u2ok 0
    ifl2 h HSMALL cone_near cone_roots
    min lo 1000q lo         ; (an empty run may hold a saturated bound)
    max hi -1000q hi
    shl lo QSH lo           ; back to voxel units, widened by WIDEN voxels
    shl hi QSH hi
    sub lo WIDEN lo
    add hi WIDEN hi
    add sz lo t1            ; k0 = floor(sz + lo - 0.5), k1 = floor(sz + hi - 0.5)
    sub t1 HALF t1
    shr t1 16 k0
    add sz hi t1
    sub t1 HALF t1
    shr t1 16 k1
    ifgr k0 k1
    mulq wx dx t1           ; T0 = wx dx + wy dy
    mulq wy dy t2
    add t1 t2 T0
    mulq wy dz K1           ; v x d = (wy dz - u dy, u dx - wx dz, c3)
    mulq wx dz K2
    abs A2 t1
    ifl t1 REFA cone_refine ; a near-critical cone: the run found by the exact test
    ifgr k0 k1
    mul i NJK colkey        ; colkey = i NJK + j NK + KOFF, so that colkey + k is the key of (i, j, k)
    mul j NK t1
    add colkey t1 colkey
    add colkey KOFF colkey
    add colkey k0 key
    add colkey k1 key1
    call srch_column
    sub k1 k0 t1            ; room for the whole run and a sentinel, checked once a column
    add t1 st_n t1
    ifge t1 capm1 upd_full
    shl k0 16 u             ; u = k0 + 0.5 - sz
    add u HALF u
    sub u sz u
    wle key key1 cone_vstep
    ife nx 1 upd_last       ; once a column, not once a point appended
    ret

cone_vstep:
    call cone_voxel
    add u ONE u
    add key 1 key
    ret

; cone_refine: near the critical orientation (|A2| < REFA: one side of the cone's surface nearly vertical) the
; conservative run [k0, k1] can be far longer than the column's chord. The voxels inside form one contiguous
; run (a line meets the convex cone-and-ball in one interval) and the root u2 is one of its ends: a voxel
; within 2 of u2 that passes the exact test anchors two binary searches (with the same test) for the run's ends.
; A run's ends are u2, the far root or the sphere, and the far root is beyond the sphere or u2 is the other
; end, so when neither the voxels near u2 nor those at the sphere's ends are inside, the column holds none.
; Without u2: a column with no root and A2 of unknown sign tries the sphere's ends only; a column near the
; apex keeps its run.
cone_refine:
    ifer u2ok 0
    sub k1 k0 t1
    iflr t1 REFMIN
    ife u2ok 2 cone_refine_ends
    ifer u2ok 2
    min u2 1000q t1
    max t1 -1000q t1
    shl t1 QSH t1
    add sz t1 t1
    sub t1 HALF t1
    shr t1 16 ka            ; the voxel at u2
    mov kin NOKIN
    ifge ga GREF cone_try_u2 ; u2 is accurate unless the column grazes the cone (small ga)
    call cone_try_mid
    call cone_try_ends
    ife kin NOKIN cone_sample
    ife kin NOKIN cone_none
    ifer kin NOKIN
    call cone_bsearch_ends
    ret

cone_bsearch_ends:          ; from the anchor kin, the run's two ends by binary search
    sub k0 1 blo            ; the first voxel inside: blo outside (or before k0), bhi inside
    mov bhi kin
    sub bhi blo gap
    wg gap 1 cone_bs_left
    mov k0 bhi
    mov blo kin             ; the last voxel inside: blo inside, bhi outside (or after k1)
    add k1 1 bhi
    sub bhi blo gap
    wg gap 1 cone_bs_right
    mov k1 blo
    ret

cone_refine_ends:           ; no root and A2 of unknown sign: a run, if any, reaches the sphere's end
    mov kin NOKIN
    call cone_try_ends
    ife kin NOKIN cone_none
    ifer kin NOKIN
    call cone_bsearch_ends
    ret

cone_none:                  ; no voxel inside at any end the run could have, nor on the samples: none
    sub k0 1 k1
    ret

; cone_sample: a grazing column (u2 may be off by a few voxels) with no anchor yet: every second voxel of the
; run is tried, so a run of two voxels or more is found.
cone_sample:
    ifger ga GREF
    add k0 3 kt
    wle kt k1 cone_sample_one
    ret

cone_sample_one:
    call cone_try
    add kt 2 kt
    ifne kin NOKIN cone_sample_stop
    ret

cone_sample_stop:
    add k1 1 kt
    ret

cone_try_u2:                ; the voxels within 2 of u2 (u2's own voxel may be just outside)
    mov kt ka
    call cone_try
    add ka 1 kt
    call cone_try
    sub ka 1 kt
    call cone_try
    add ka 2 kt
    call cone_try
    sub ka 2 kt
    call cone_try
    ret

cone_try_mid:               ; the middle of the run (a grazing column's run lies around the double root)
    ifger ga GREF
    add k0 k1 km
    shr km 1 km
    mov kt km
    call cone_try
    add km 1 kt
    call cone_try
    sub km 1 kt
    call cone_try
    add km 2 kt
    call cone_try
    sub km 2 kt
    call cone_try
    ret

cone_try_ends:              ; the sphere's ends (the run of a clipped piece ends there)
    mov kt k0
    call cone_try
    add k0 1 kt
    call cone_try
    add k0 2 kt
    call cone_try
    mov kt k1
    call cone_try
    sub k1 1 kt
    call cone_try
    sub k1 2 kt
    call cone_try
    ret

cone_try:                   ; kin = kt, if no anchor yet, kt within [k0, k1] and inside
    ifner kin NOKIN
    iflr kt k0
    ifgr kt k1
    call cone_in
    ift inside cone_take
    ret

cone_take:
    mov kin kt
    ret

cone_bs_left:
    add blo bhi kt
    shr kt 1 kt
    call cone_in
    ift2 inside cone_bs_hi cone_bs_lo
    sub bhi blo gap
    ret

cone_bs_right:
    add blo bhi kt
    shr kt 1 kt
    call cone_in
    ift2 inside cone_bs_lo cone_bs_hi
    sub bhi blo gap
    ret

cone_bs_hi:
    mov bhi kt
    ret

cone_bs_lo:
    mov blo kt
    ret

; cone_in: inside = whether voxel kt of this column passes cone_voxel's exact test (the same arithmetic).
cone_in:
    mov inside 0
    shl kt 16 ut
    add ut HALF ut
    sub ut sz ut
    hyp h ut t1
    ifgr t1 L
    mulq ut dz t1
    add T0 t1 t4            ; distance along the axis
    mulq ut dy t1
    sub K1 t1 t2
    mulq ut dx t1
    sub t1 K2 t3
    hyp t2 t3 t1
    hyp t1 c3 t1            ; distance from the axis
    mulq t1 COTB t1
    ifgr t1 t4
    mov inside 1
    ret

; cone_roots: narrow [lo, hi] (in QS units) to the front nappe of the cone (the desktop's case analysis).
; The discriminant's root sD is taken with ga -+ GERR, whichever widens the result. The root u2 = Cq / qq is
; well conditioned; the other, qq / A2, carries A2's rounding (about 6 ulp) divided
; by |A2|, so it is taken as the interval [rlo, rhi] of qq / (A2 -+ ADELTA) and every bound below is the
; conservative one. When |A2| <= AUNK its sign is not known and the sphere's interval is kept.
cone_roots:
    shr c3 QSH t1
    abs t1 t1
    mulq hq SINB t2
    sub t2 t1 ga            ; ga = sin(b) h - |c3| (< 0: the vertical line passes outside the double cone)
    ifl ga GTOL cone_noroot
    iflr ga GTOL
    add t2 t1 gb
    sqrtq gb gb             ; sqrt(gb), for sD = cos(b) sqrt(ga gb), taken with ga -+ GERR (ga's rounding):
    ifl2 A2 0 cone_sd_hi cone_sd_lo
    mulq hq COSB t1
    sub nt t1 t2
    add nt t1 t3
    mulq t2 t3 Cq
    ifge2 bh 0 cone_qpos cone_qneg
    ifer qq 0               ; bh = D = 0: keep the sphere's interval
    divq Cq qq u2           ; the well-conditioned root
    mov u2ok 1
    abs A2 t1
    ifler t1 AUNK
    add A2 ADELTA t1        ; the other root, as an interval
    divq qq t1 t2
    sub A2 ADELTA t1
    divq qq t1 t3
    min t2 t3 rlo
    max t2 t3 rhi
    ifl2 A2 0 cone_between cone_outside
    ret

; cone_near: a column within HSMALL voxels of the apex, where the quadratic's coefficients are too small for
; Q16.16. Linear bounds instead, all necessary conditions (so conservative): the front half-space,
; nt + u dz >= -1 voxel; and, the distance from the axis being at least the component of v along the unit
; vector (e_z - dz d) / dh (dh^2 = 1 - dz^2), |u dh^2 - dz nt| <= dh tan(b) (nt + u dz), two linear bounds
; on u, used when their coefficient is at least NEARC (else they would amplify rounding).
cone_near:
    ifne dz 0 cone_near_half
    mulq DHT dz t1
    sub DH2 t1 t2           ; u (dh^2 - dh tan(b) dz) <= nt (dz + dh tan(b))
    add dz DHT t3
    mulq nt t3 t3
    ifge t2 NEARC cone_near_hi
    add DH2 t1 t2           ; u (dh^2 + dh tan(b) dz) >= nt (dz - dh tan(b))
    sub dz DHT t3
    mulq nt t3 t3
    ifge t2 NEARC cone_near_lo
    ret

cone_near_half:
    shr ONE QSH t1          ; one voxel in QS units
    add nt t1 t1
    neg t1 t1
    divq t1 dz t1           ; u where nt + u dz = -1 voxel
    ifg2 dz 0 cone_lo_t1 cone_hi_t1
    ret

cone_near_hi:
    divq t3 t2 t3
    min hi t3 hi
    ret

cone_near_lo:
    divq t3 t2 t3
    max lo t3 lo
    ret

cone_lo_t1:
    max lo t1 lo
    ret

cone_hi_t1:
    min hi t1 hi
    ret

cone_noroot:                ; no real root: q keeps the sign of A2 (unless that sign is not known)
    ifl A2 NAUNK cone_empty
    ifg A2 AUNK cone_nappe
    mov u2ok 2              ; A2's sign not known: if there is a run it reaches the sphere (cone_refine)
    ret

cone_sd_hi:                 ; A2 < 0 (between the roots): the larger sD widens the interval
    add ga GERR t3
    sqrtq t3 t3
    mulq t3 gb t3
    mulq COSB t3 sD
    ret

cone_sd_lo:                 ; A2 > 0 (outside the roots): the smaller sD widens the front piece
    sub ga GERR t3
    max t3 0 t3
    sqrtq t3 t3
    mulq t3 gb t3
    mulq COSB t3 sD
    ret

cone_qpos:
    add bh sD qq
    neg qq qq
    ret

cone_qneg:
    sub sD bh qq
    ret

cone_between:               ; A2 < 0: q >= 0 between the roots: the hull of u2 and [rlo, rhi] ...
    min u2 rlo t1
    max u2 rhi t2
    max lo t1 lo
    min hi t2 hi
    mulq lo dz t1           ; ... unless all of it lies behind the apex (the back nappe): nt + u dz < 0 at both ends
    add nt t1 t1
    mulq hi dz t2
    add nt t2 t2
    max t1 t2 t1
    ifl t1 0 cone_empty
    ret

cone_outside:               ; A2 > 0 (the axis within beta of the vertical): q >= 0 outside the roots
    ifg2 dz 0 cone_out_up cone_out_down
    ret

cone_out_up:                ; front piece: above the larger root, at least max(u2, rlo)
    max u2 rlo t1
    max lo t1 lo
    ret

cone_out_down:              ; front piece: below the smaller root, at most min(u2, rhi)
    min u2 rhi t1
    min hi t1 hi
    ret

cone_nappe:                 ; no root: the front nappe starts where nt + u dz = 0
    neg nt t1
    divq t1 dz u2
    ifg2 dz 0 cone_lo_u2 cone_hi_u2
    ret

cone_lo_u2:
    max lo u2 lo
    ret

cone_hi_u2:
    min hi u2 hi
    ret

cone_empty:                 ; make the run empty: lo > hi, even after widening
    mov lo 1000q
    mov hi -1000q
    ret

; cone_voxel: voxel `key` at height u above the apex; exact test, model, and the store.
cone_voxel:
    hyp h u r               ; r = |v|
    ifgr r L                ; beyond A + tol: Region III
    mulq u dz t1
    add T0 t1 xp            ; distance along the axis
    mulq u dy t1
    sub K1 t1 c1
    mulq u dx t1
    sub t1 K2 cc2
    hyp c1 cc2 t1
    hyp t1 c3 rho           ; distance from the axis
    mulq rho COTB t1
    ifgr t1 xp              ; alpha > beta (or behind the apex)
    ifl2 r FLATLIM cone_region2_flat cone_model
    call upd_put
    ret

; cone_model: P(occupied) of a voxel at distance r, angle al = atan2(rho, xp), from the mean m of (R - r)/R and
; (beta - alpha)/beta (each floored at 0): s = m (the book's) or m/2 (bounded, spread), floored once; Region II
; (r < ALO) gives F2 - s, Region I OCC0 + x / (NN - N2 x) with x = s OCC (see NUMBERS at the top).
cone_model:
    atan2 rho xp al
    sub RV r t1
    divq t1 RV tr
    max tr 0 tr
    mulq al INVB t1
    sub ONE t1 ta
    max ta 0 ta
    add tr ta s
    shr s SHV s             ; the mean, or its half (floored); a no-return's weighted
    ifl2 r ALO cone_region2 cone_region1
    ret

cone_region2:
    sub F2 s pnew
    min pnew PFMAX pnew     ; a no-return is no evidence of anything solid: capped at 0.5 (desktop's rule)
    ret

; cone_region2_flat: Region II with the angular term 1 (FLAT2, see NUMBERS): s = ((R - r)/R + 1) / 2^SHV, no
; alpha: a line's Region II (line_region2's terms) inlined, so that it costs no call and its instructions
; count as the cone's model, not the line's.
cone_region2_flat:
    sub RV r t1
    divq t1 RV tr
    max tr 0 tr
    add tr ONE s
    shr s SHV s
    sub F2 s pnew
    min pnew PFMAX pnew
    ret

cone_region1:
    mulq s OCC pnew         ; x
    mulq pnew N2 t1
    sub NN t1 t1            ; n - 2 (n - 1) x: 1 without spread, else >= 1 as x <= 1/2 (no overflow)
    divq pnew t1 pnew       ; the spread's share of x (x itself when n = 1)
    add pnew OCC0 pnew
    ret

; ===========================================================================================================
; line_build: the voxels the ray crosses (Amanatides & Woo, OctoMap's tie rule), each with the model at the
; midpoint of its crossing [t0, t1] (t in voxel units), the angular term 1 (the axis). A voxel is Region II if
; t1 <= ALO = A - E; Region I if t1 > A1LO = A - OCCL (OCCL = LBS E, the line band share's half width) with r
; clipped into [A1LO, L], L = A + OCCL; between the two (LBS < 1) it is not touched. The end point's voxel
; (ENDK, floor(s + A d)) is Region I whatever its crossing (the desktop's rule: with OCCL = 0 it is the only
; one), and is appended after the walk if the walk passed beside it or stopped at its face (seen = 0).
; Traversal order, so each voxel is sought.
line_build:
    shr sx 16 cx
    shr sy 16 cy
    shr sz 16 cz
    mov v0 dx               ; axis x
    mov v1 sx
    mov v2 cx
    call line_axis
    mov stx o0
    mov tmx o1
    mov tdx o2
    mov v0 dy               ; axis y
    mov v1 sy
    mov v2 cy
    call line_axis
    mov sty o0
    mov tmy o1
    mov tdy o2
    mov v0 dz               ; axis z
    mov v1 sz
    mov v2 cz
    call line_axis
    mov stz o0
    mov tmz o1
    mov tdz o2
    mul cx NJK colkey       ; the first voxel's column key, cx NJK + cy NK + KOFF; a step in x or y adds its stride
    mul cy NK t1
    add colkey t1 colkey
    add colkey KOFF colkey
    mul stx NJK dcx
    mul sty NK dcy
    mov t0 0
    mov t1p -1
    wl t1p L line_step
    ife seen 0 line_end_last
    ret

line_end_last:              ; the end point's voxel, r = A (A clipped into [A1LO, L])
    mov colkey ENDC
    mov key ENDK
    mov t0 A
    mov tnext A
    call line_region1
    ret

; line_axis: for direction v0, origin v1, cell v2 -> step o0, first boundary t o1, t between boundaries o2.
line_axis:
    mov o0 0
    mov o1 BIG
    mov o2 BIG
    ifg v0 0 line_axis_pos
    ifl v0 0 line_axis_neg
    ret

line_axis_pos:
    mov o0 1
    add v2 1 t1
    shl t1 16 t1
    sub t1 v1 t1
    divq t1 v0 o1
    divq ONE v0 o2
    min o2 TCAP o2
    ret

line_axis_neg:
    mov o0 -1
    shl v2 16 t1
    sub t1 v1 t1
    divq t1 v0 o1
    neg v0 t2
    divq ONE t2 o2
    min o2 TCAP o2
    ret

line_step:
    min tmx tmy tnext
    min tnext tmz tnext     ; this voxel is crossed over [t0, tnext]
    add colkey cz key       ; key of voxel (cx, cy, cz): colkey + cz (wrapping, as the products it stands for)
    ifle2 tnext ALO line_region2 line_band
    mov t1p tnext
    ifl2 tmx tmy line_x_or_z line_y_or_z
    ret

line_band:                  ; beyond Region II (the end point's voxel is: t1 >= A > A - E): the end point's
    ife2 key ENDK line_end line_inband
    ret

line_inband:                ; Region I, or (LBS < 1) the untouched gap before it
    ifg tnext T1LO line_region1
    ret

line_end:
    mov seen 1
    call line_region1
    ret

line_store:                 ; fuse pnew into voxel `key` of column colkey
    call srch_seek
    ifge st_n capm1 upd_full
    call upd_put
    ife nx 1 upd_last
    ret

line_region2:               ; r = (t0 + min(tnext, L)) / 2; then the terms s = (max(0, (R - r)/R) + 1) / 2^SHV (the
                            ; book's mean, or its half: bounded), inline: a call and a return a voxel less
    min tnext L t1
    add t0 t1 r
    shr r 1 r
    sub RV r t1
    divq t1 RV tr
    max tr 0 tr
    add tr ONE s
    shr s SHV s
    sub F2 s pnew
    min pnew PFMAX pnew
    call line_store
    ret

line_region1:               ; r = clip((t0 + tnext) / 2, A1LO, L)
    add t0 tnext r
    shr r 1 r
    max r A1LO r
    min r L r
    sub RV r t1             ; the terms s, as line_region2's
    divq t1 RV tr
    max tr 0 tr
    add tr ONE s
    shr s SHV s
    mulq s OCC pnew
    add pnew OCC0 pnew
    call line_store
    ret

line_x_or_z:
    ifl2 tmx tmz line_go_x line_go_z
    ret

line_y_or_z:
    ifl2 tmy tmz line_go_y line_go_z
    ret

line_go_x:
    mov t0 tmx
    add colkey dcx colkey   ; cx + stx
    add tmx tdx tmx
    ret

line_go_y:
    mov t0 tmy
    add colkey dcy colkey   ; cy + sty
    add tmy tdy tmy
    ret

line_go_z:
    mov t0 tmz
    add cz stz cz
    add tmz tdz tmz
    ret

; ===========================================================================================================
; srch_column: the cursor into column colkey, at or below the key `key` (SCRS if the column is not stored: hh
; is then the free entry its first insertion takes); csent its sentinel. On return, as after every store
; operation, nx = st_next[cur] and nk = st_key[nx] (the merge walk reads them without loading).
srch_column:
    mul colkey HMUL hh      ; the top HSH.. bits of colkey times Knuth's constant
    shr hh HSH hh
    and hh HMASK hh
    mov hgo 1
    wt hgo srch_probe
    mov ccol colkey
    mov csent cur
    mov ck KHEAD
    mov nx 1                ; a column not stored: the tail next
    mov nk BIG
    ifne cur SCRS srch_end
    ret

; srch_end: from whichever end of the stored column is nearer the key (by key, the points being about evenly
; spread): from the sentinel forwards (the merge walk), or from the column's last point (the sentinel's st_prev)
; backwards to the last point at or below the key.
srch_end:
    add NXB cur t
    mv t nx
    add KEYB nx t
    mv t nk
    add PVB cur t
    mv t last
    add KEYB last t
    mv t lk
    sub key nk t1           ; key - first key against last key - key
    sub lk key t2
    ifl t2 t1 srch_from_last
    ret

srch_from_last:
    mov cur last
    mov ck lk
    mov nx 1
    mov nk BIG
    wg ck key srch_stepback
    ret

srch_probe:
    add HKB hh t
    mv t hk
    ife2 hk colkey srch_hit srch_miss
    ret

srch_hit:
    add HSB hh t
    mv t cur
    mov hgo 0
    ret

srch_miss:
    ife2 hk KHEAD srch_pending srch_next
    ret

srch_pending:               ; a free entry: the column is not stored
    mov cur SCRS
    mov hgo 0
    ret

srch_next:
    add hh 1 hh
    and hh HMASK hh
    ret

; srch_seek: the line's search for voxel `key` of column colkey: the column's sentinel, unless the cursor is in
; that column already; then back along the list while the cursor's key is above the key (keys descending).
srch_seek:
    ifne2 colkey ccol srch_column srch_back
    ret

srch_back:
    wg ck key srch_stepback
    ret

srch_stepback:
    mov nx cur
    mov nk ck
    add PVB cur t
    mv t cur
    add KEYB cur t
    mv t ck
    ret

; srch_step: one step of the merge walk (cur to its next node).
srch_step:
    mov cur nx
    mov ck nk
    add NXB cur t
    mv t nx
    add KEYB nx t
    mv t nk
    ret

; ===========================================================================================================
; upd_put: fuse P = pnew into the voxel `key`: found (st_key[cur] == key) -> formula 4 with its P_-1;
; not found -> a new point after cur, with P_-1 = PRIOR. The cursor ends on the voxel.
upd_put:
    wle nk key srch_step    ; the merge walk: past every point below the key
    ife2 ck key upd_existing upd_insert
    ret

upd_existing:
    add PB cur t
    mv t pold
    call upd_bayes
    add PB cur t
    vm post t
    ret

upd_insert:                 ; the new point goes to slot st_n
    ife cur SCRS upd_column ; the column's first point: store the column first
    call upd_bayes_prior
    add KEYB st_n t
    vm key t                ; st_key[new] = key
    add PB st_n t
    vm post t               ; st_p[new] = post
    add NXB st_n t
    vm nx t                 ; st_next[new] = next[cur]
    add PVB st_n t
    vm cur t                ; st_prev[new] = cur
    add PVB nx t
    vm st_n t               ; st_prev[next[cur]] = new
    add NXB cur t
    vm st_n t               ; st_next[cur] = new
    mov cur st_n
    mov ck key
    add st_n 1 st_n
    ret

upd_last:                   ; the cursor is the column's last point (nx the tail): its sentinel's st_prev
    add PVB csent t
    vm cur t
    ret

upd_column:                 ; column colkey into hash entry hh, its sentinel into slot st_n (nx is the tail)
    ifge ncol COLCAP upd_colfull
    add HKB hh t
    vm colkey t
    add HSB hh t
    vm st_n t
    add KEYB st_n t
    vm KHEAD t
    add NXB st_n t
    vm 1 t
    mov cur st_n
    mov csent st_n
    add st_n 1 st_n
    add ncol 1 ncol
    ret

upd_full:                   ; no free slot: st_full = 1 and stop (the host reports it)
    mov st_full 1
    halt

upd_colfull:                ; the hash table holds COLCAP columns: st_full = 2 and stop
    mov st_full 2
    halt

; upd_bayes: formula 4, post = P P-1 / (P P-1 + (1 - P)(1 - P-1)), saturated to [PMIN, PMAX].
upd_bayes:
    mulq pnew pold num
    sub ONE pnew q1
    sub ONE pold q2
    mulq q1 q2 den
    add den num den
    max den 1 den
    divq num den post
    max post PMIN post
    min post PMAX post
    ret

; upd_bayes_prior: formula 4 with P_-1 = PRIOR (a new point); den >= NPRIOR (1 - P) + PRIOR P > 0.
upd_bayes_prior:
    mulq pnew PRIOR num
    sub ONE pnew q1
    mulq q1 NPRIOR den
    add den num den
    divq num den post
    max post PMIN post
    min post PMAX post
    ret

; ===========================================================================================================

